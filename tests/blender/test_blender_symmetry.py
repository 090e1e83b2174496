"""Symmetry: a handle's motion mirrored onto the mirror images of its vertices, in real bpy."""

import bpy
import numpy as np
import pytest
from mathutils import Euler, Matrix

from laplace_addon.blender import api, mesh_io, poses, session
from laplace_addon.core.symmetry import asymmetry, find_mirror, reflect

from .conftest import activate, add_empty, make_strip


def make_symmetric_strip():
    """``make_strip`` turned to lie along y, so symmetric across its local X.

    Groups: "fixed" (the whole end at y min) and "side" (the tip at y max, x > 0 only).
    """
    obj = make_strip()
    obj.rotation_euler = (0.0, 0.0, np.pi / 2)
    bpy.ops.object.transform_apply(rotation=True)
    positions = mesh_io.read_positions(obj.data)
    # The rotation leaves float32 rounding on x; an exactly symmetric rest keeps the test sharp.
    mirror = find_mirror(positions, "X")
    positions = 0.5 * (positions + reflect(positions[mirror.indices], 0))
    mesh_io.write_positions(obj.data, positions)
    y = positions[:, 1]
    mesh_io.set_vertex_group(obj, "fixed", np.flatnonzero(y < y.min() + 1e-6))
    side = (y > y.max() - 1e-6) & (positions[:, 0] > 1e-6)
    mesh_io.set_vertex_group(obj, "side", np.flatnonzero(side))
    return obj


def set_up_side_handle(obj, method):
    settings = obj.laplace_deform
    settings.anchor_group = "fixed"
    settings.method = method
    settings.symmetry = True
    settings.symmetry_axis = "X"
    side = mesh_io.vertex_group_indices(obj, "side")
    empty = add_empty("Side", mesh_io.read_positions(obj.data)[side].mean(axis=0).tolist())
    handle = settings.handles.add()
    handle.vertex_group, handle.empty = "side", empty
    poses.record_reference(obj, handle)
    return empty


MOTION = Matrix.Translation((0.4, 0.3, 0.8)) @ Euler((0.3, 0.2, 0.25)).to_matrix().to_4x4()


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_a_mirrored_handle_moves_by_the_mirrored_motion_and_the_result_stays_symmetric(
    addon, method
):
    obj = make_symmetric_strip()
    empty = set_up_side_handle(obj, method)
    activate(obj)
    rest = mesh_io.read_positions(obj.data)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    assert 0.0 <= obj.laplace_deform.mirror_gap < 1e-9

    empty.matrix_world = MOTION @ empty.matrix_world
    bpy.context.view_layer.update()

    binding = session.lookup_any(obj)
    deltas, _ = poses.handle_deltas(obj)
    solved = binding.solve(deltas, warm_start=False)  # float64, before Blender's float32
    mirror = binding.mirror
    size = float(np.ptp(rest, axis=0).max())
    assert asymmetry(mirror, solved) < 1e-9 * size
    shown = mesh_io.read_positions(obj.data)
    assert asymmetry(mirror, shown) < 1e-5 * size
    side = mesh_io.vertex_group_indices(obj, "side")
    images = mirror.indices[side]
    reflection = np.diag([-1.0, 1.0, 1.0, 1.0])
    mirrored = reflection @ deltas[0] @ reflection
    expected = rest[images] @ mirrored[:3, :3].T + mirrored[:3, 3]
    np.testing.assert_allclose(shown[images], expected, atol=1e-5)
    assert np.abs(shown[images] - rest[images]).max() > 0.5  # it did move


def test_without_symmetry_the_other_side_does_not_follow(addon):
    obj = make_symmetric_strip()
    empty = set_up_side_handle(obj, "arap")
    obj.laplace_deform.symmetry = False
    activate(obj)
    rest = mesh_io.read_positions(obj.data)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    empty.matrix_world = MOTION @ empty.matrix_world
    bpy.context.view_layer.update()
    mirror = find_mirror(rest, "X")
    assert asymmetry(mirror, mesh_io.read_positions(obj.data)) > 0.1


def test_bind_refuses_a_mesh_that_is_not_symmetric_naming_the_axis(addon):
    obj = make_symmetric_strip()
    set_up_side_handle(obj, "arap")
    positions = mesh_io.read_positions(obj.data)
    positions[5, 0] += 0.05
    positions = mesh_io.write_positions(obj.data, positions).reshape(-1, 3)  # as stored
    activate(obj)
    with pytest.raises(RuntimeError, match="not symmetric across X"):
        bpy.ops.laplace.bind()
    assert not obj.laplace_deform.is_bound
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), positions)


def test_bind_reports_the_axis_the_gap_and_the_tolerance(addon):
    obj = make_symmetric_strip()
    set_up_side_handle(obj, "lse")
    obj.laplace_deform.symmetry_tolerance = 1e-3
    info = api.bind(obj)
    assert info["symmetry"] == "X" and 0.0 <= info["mirror_gap"] < 1e-9


def test_deform_object_and_the_deform_operator_mirror_too(addon):
    obj = make_symmetric_strip()
    rest = mesh_io.read_positions(obj.data)
    info = api.deform_object(
        obj, anchors="fixed", handles={"side": MOTION}, method="lse", symmetry="X"
    )
    assert info["mirror_gap"] < 1e-9
    mirror = find_mirror(rest, "X")
    once = mesh_io.read_positions(obj.data)
    assert asymmetry(mirror, once) < 1e-5
    assert np.abs(once - rest).max() > 0.5
    api.reset(obj)
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-6)


def test_symmetry_switched_on_while_bound_applies_at_the_next_update(addon):
    obj = make_symmetric_strip()
    empty = set_up_side_handle(obj, "lse")
    obj.laplace_deform.symmetry = False
    activate(obj)
    rest = mesh_io.read_positions(obj.data)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    obj.laplace_deform.symmetry = True
    empty.matrix_world = MOTION @ empty.matrix_world
    bpy.context.view_layer.update()
    assert session.lookup_any(obj).mirror is not None
    assert asymmetry(find_mirror(rest, "X"), mesh_io.read_positions(obj.data)) < 1e-5


def test_the_mirror_is_found_again_after_undo_or_reopening(addon):
    # Undo and load drop the session's bindings; the next update rebinds from the file.
    obj = make_symmetric_strip()
    empty = set_up_side_handle(obj, "arap")
    activate(obj)
    rest = mesh_io.read_positions(obj.data)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    session.clear()
    empty.matrix_world = MOTION @ empty.matrix_world
    bpy.context.view_layer.update()
    assert session.lookup_any(obj).mirror is not None
    assert asymmetry(find_mirror(rest, "X"), mesh_io.read_positions(obj.data)) < 1e-5


def test_the_panel_shows_the_largest_gap_of_the_bind(addon):
    from .test_blender_panel import labels
    from .test_blender_register import draw_panels

    obj = make_symmetric_strip()
    set_up_side_handle(obj, "lse")
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    shown = " ".join(labels(draw_panels(bpy.context)))
    assert f"Largest gap at Bind: {obj.laplace_deform.mirror_gap:.1e} of the diagonal" in shown
