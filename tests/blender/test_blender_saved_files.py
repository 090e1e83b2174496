"""A ``.blend`` saved by an earlier version of the add-on opens and keeps working.

``fixtures/bound_scene_v1.blend`` was written by ``fixtures/make_bound_scene_v1.py``
with bpy 4.2 LTS and the add-on as it was before the Blender layer's stored state
moved into ``blender.stored``: a 21 × 5 grid bound with ARAP, its tip Empty lifted
0.5. Its keys are spelled out here on purpose: they are the file format.
"""

from pathlib import Path

import bpy
import numpy as np
import pytest

from laplace_addon.blender import mesh_io

from .conftest import activate, bound_names

FIXTURE = Path(__file__).with_name("fixtures") / "bound_scene_v1.blend"
LIFT = 0.5


@pytest.fixture
def opened(addon):
    """The saved scene opened with the add-on registered: (grid, its tip Empty, groups)."""
    bpy.ops.wm.open_mainfile(filepath=str(FIXTURE))
    obj, empty = bpy.data.objects["Grid"], bpy.data.objects["Grid tip"]
    activate(obj)
    fixed = mesh_io.vertex_group_indices(obj, "fixed")
    tip = mesh_io.vertex_group_indices(obj, "tip")
    return obj, empty, fixed, tip


def stored_rest(obj):
    return mesh_io.read_point_vectors(obj.data, ".laplace_rest")


def test_the_saved_scene_opens_bound_and_posed(opened):
    obj, empty, _, tip = opened
    assert obj.laplace_deform.is_bound and obj.laplace_deform.method == "arap"
    assert obj.laplace_deform.handles[0].empty == empty
    assert bound_names() == set()  # nothing factored until the first move
    np.testing.assert_allclose(mesh_io.read_positions(obj.data)[tip, 2], LIFT, atol=1e-6)
    np.testing.assert_array_equal(stored_rest(obj)[:, 2], 0.0)  # the flat grid


def test_the_first_move_rebinds_and_the_mesh_follows(opened):
    obj, empty, fixed, tip = opened
    rest = stored_rest(obj)
    empty.location.z += 0.5
    bpy.context.view_layer.update()

    assert bound_names() == {"Grid"}
    assert obj.laplace_deform.status == ""
    positions = mesh_io.read_positions(obj.data)
    # Hard constraints: the tip moved exactly as its Empty did, the anchors not at all.
    np.testing.assert_allclose(positions[tip], rest[tip] + [0.0, 0.0, 2 * LIFT], atol=1e-6)
    np.testing.assert_allclose(positions[fixed], rest[fixed], atol=1e-12)
    free = np.setdiff1d(np.arange(len(rest)), np.union1d(fixed, tip))
    assert positions[free, 2].min() > 0.0 and positions[free, 2].max() < 2 * LIFT


def test_reset_puts_back_the_rest_shape_and_the_empty(opened):
    obj, empty, _, tip = opened
    rest = stored_rest(obj)
    assert bpy.ops.laplace.reset() == {"FINISHED"}
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-12)
    np.testing.assert_allclose(np.array(empty.location), rest[tip].mean(axis=0), atol=1e-6)
    assert obj.laplace_deform.is_bound


def test_apply_keeps_the_pose_as_the_new_rest(opened):
    obj, _, _, _ = opened
    posed = mesh_io.read_positions(obj.data)
    assert bpy.ops.laplace.apply() == {"FINISHED"}
    assert not obj.laplace_deform.is_bound and stored_rest(obj) is None
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), posed, atol=1e-12)
    # Bound again, the pose is the rest shape: the Empty where it stands means no motion.
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), posed, atol=1e-6)


def test_unbind_restores_the_rest_shape_and_drops_the_stored_state(opened):
    obj, _, _, _ = opened
    rest = stored_rest(obj)
    assert bpy.ops.laplace.unbind() == {"FINISHED"}
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-12)
    assert not obj.laplace_deform.is_bound
    assert stored_rest(obj) is None and mesh_io.read_point_ints(obj.data, ".laplace_role") is None
    assert not {key for key, _ in obj.data.items() if key.startswith("_laplace")}
