"""Every operator through ``bpy.ops`` on real meshes, and deform_object against laplace.deform."""

import bpy
import numpy as np
import pytest
from mathutils import Matrix

import laplace_addon
from laplace_addon.blender import lifecycle, mesh_io, session, stored

from .conftest import activate, bound_names, make_strip, select_in_edit_mode, set_up_handles


def test_add_handle_makes_a_group_and_an_empty_from_the_edit_mode_selection(addon):
    obj = make_strip()
    activate(obj)
    tip = mesh_io.vertex_group_indices(obj, "tip")
    select_in_edit_mode(obj, tip)

    assert bpy.ops.laplace.add_handle() == {"FINISHED"}

    assert obj.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    handle = obj.laplace_deform.handles[0]
    np.testing.assert_array_equal(mesh_io.vertex_group_indices(obj, handle.vertex_group), tip)
    centroid = mesh_io.read_positions(obj.data)[tip].mean(axis=0)
    np.testing.assert_allclose(np.array(handle.empty.location), centroid, atol=1e-6)
    assert handle.empty.type == "EMPTY"
    assert handle.empty.name in bpy.context.scene.objects


def test_add_handle_with_nothing_selected_reports_and_adds_nothing(addon):
    obj = make_strip()
    activate(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    groups_before = len(obj.vertex_groups)

    with pytest.raises(RuntimeError, match="Error: no vertices of 'Strip' are selected"):
        bpy.ops.laplace.add_handle()

    assert obj.mode == "EDIT"
    assert len(obj.vertex_groups) == groups_before
    assert len(obj.laplace_deform.handles) == 0


def test_add_handle_needs_edit_mode(addon):
    obj = make_strip()
    activate(obj)
    assert not bpy.ops.laplace.add_handle.poll()


def test_remove_handle_drops_the_list_entry_only(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)

    assert bpy.ops.laplace.remove_handle() == {"FINISHED"}

    assert len(obj.laplace_deform.handles) == 0
    assert "tip" in obj.vertex_groups and empty.name in bpy.data.objects


def test_bind_then_unbind_restores_rest_and_frees_the_cache(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)
    rest = mesh_io.read_positions(obj.data)

    assert bpy.ops.laplace.bind() == {"FINISHED"}
    assert obj.laplace_deform.is_bound and bound_names() == {"Strip"}
    assert obj.laplace_deform.bind_seconds > 0
    assert ".laplace_rest" in obj.data.attributes and ".laplace_role" in obj.data.attributes
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    assert not np.allclose(mesh_io.read_positions(obj.data), rest)

    assert bpy.ops.laplace.unbind() == {"FINISHED"}

    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-6)
    assert not obj.laplace_deform.is_bound and bound_names() == set()
    assert ".laplace_rest" not in obj.data.attributes
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), rest.astype(np.float32))


def test_bind_takes_each_empty_pose_once(addon, monkeypatch):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)
    posed = []
    take_pose = lifecycle.local_matrix

    def counted_pose(mesh_object, handle_object, depsgraph=None):
        posed.append(handle_object.name)
        return take_pose(mesh_object, handle_object, depsgraph)

    monkeypatch.setattr(lifecycle, "local_matrix", counted_pose)

    lifecycle.bind(obj)

    # The pose that was checked for a zero scale is the one recorded.
    assert posed == [empty.name]
    np.testing.assert_allclose(
        stored.pose(obj.laplace_deform.handles[0].bind_matrix),
        take_pose(obj, empty),
        atol=1e-6,
    )


def make_sheared_strip(name="Strip"):
    """``make_strip`` sheared along x: parallelogram faces, whose triangles have obtuse
    angles and so negative cotangent weights."""
    obj = make_strip(name)
    positions = mesh_io.read_positions(obj.data)
    positions[:, 0] += 0.6 * positions[:, 1]
    mesh_io.write_positions(obj.data, positions)
    return obj


def test_keep_negative_weights_reaches_the_engine_at_bind(addon):
    obj = make_sheared_strip()
    empty = set_up_handles(obj)
    activate(obj)
    lifted = {}
    for keep in (False, True):
        obj.laplace_deform.keep_negative_weights = keep
        assert bpy.ops.laplace.bind() == {"FINISHED"}
        bound = session.lookup_any(obj)
        assert bound.options.keep_negative_weights is keep
        assert bound.deformer.keep_negative_weights is keep
        empty.location.z += 0.5
        bpy.context.view_layer.update()
        lifted[keep] = mesh_io.read_positions(obj.data)
        assert bpy.ops.laplace.reset() == {"FINISHED"}
        assert bpy.ops.laplace.unbind() == {"FINISHED"}
    # Off, every negative weight is raised to zero; on, only those that would make a
    # rest cell indefinite are, so the two energies and their minimizers differ.
    assert abs(lifted[True] - lifted[False]).max() > 0.05


def test_reset_returns_mesh_and_empties_to_bind_and_stays_there(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)
    bpy.ops.laplace.bind()
    rest = mesh_io.read_positions(obj.data)
    bind_location = empty.location.copy()
    empty.location.z += 1.0
    empty.rotation_euler.x = 0.5
    bpy.context.view_layer.update()

    assert bpy.ops.laplace.reset() == {"FINISHED"}
    bpy.context.view_layer.update()  # the next update must not snap back

    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-6)
    np.testing.assert_allclose(np.array(empty.location), np.array(bind_location), atol=1e-6)
    np.testing.assert_allclose(np.array(empty.rotation_euler), 0.0, atol=1e-6)


def test_apply_keeps_the_shape_as_the_new_rest(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)
    bpy.ops.laplace.bind()
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    deformed = mesh_io.read_positions(obj.data)

    assert bpy.ops.laplace.apply() == {"FINISHED"}

    assert not obj.laplace_deform.is_bound and ".laplace_rest" not in obj.data.attributes
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), deformed)
    # Binding again starts from the applied shape, with the Empty where it is now.
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), deformed, atol=1e-6)


def test_deform_operator_moves_the_handle_as_its_empty_moved(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)
    bpy.ops.laplace.bind()
    bpy.ops.laplace.unbind()
    rest = mesh_io.read_positions(obj.data)
    tip = mesh_io.vertex_group_indices(obj, "tip")
    empty.location.z += 1.0
    bpy.context.view_layer.update()  # not bound: nothing happens yet
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), rest)

    assert bpy.ops.laplace.deform() == {"FINISHED"}

    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[tip], rest[tip] + [0, 0, 1], atol=1e-5
    )
    assert obj.laplace_deform.last_iterations >= 1


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_deform_operator_and_deform_object_give_the_same_mesh(addon, method):
    lift = Matrix.Translation((0.0, 0.3, 1.0))
    by_api = make_strip("ByApi")
    set_up_handles(by_api, method=method)
    by_operator = make_strip("ByOperator")
    empty = set_up_handles(by_operator, method=method)
    activate(by_operator)
    bpy.ops.laplace.bind()
    bpy.ops.laplace.unbind()
    empty.matrix_world = lift @ empty.matrix_world
    bpy.context.view_layer.update()

    info = laplace_addon.deform_object(
        by_api, anchors="fixed", handles={"tip": lift}, method=method
    )
    assert bpy.ops.laplace.deform() == {"FINISHED"}

    deformed = mesh_io.read_positions(by_api.data)
    np.testing.assert_allclose(mesh_io.read_positions(by_operator.data), deformed, atol=1e-6)
    tip = mesh_io.vertex_group_indices(by_api, "tip")
    np.testing.assert_allclose(deformed[tip, 2] - rest_z(by_api)[tip], 1.0, atol=1e-5)
    assert info["method"] == method


def test_deform_operator_passes_keep_negative_weights_to_deform_object(addon):
    lift = Matrix.Translation((0.0, 0.0, 0.5))
    by_api = make_sheared_strip("ByApi")
    set_up_handles(by_api)
    by_operator = make_sheared_strip("ByOperator")
    empty = set_up_handles(by_operator)
    by_operator.laplace_deform.keep_negative_weights = True
    activate(by_operator)
    empty.matrix_world = lift @ empty.matrix_world
    bpy.context.view_layer.update()

    assert bpy.ops.laplace.deform() == {"FINISHED"}
    laplace_addon.deform_object(by_api, handles={"tip": lift}, keep_negative_weights=True)
    kept = mesh_io.read_positions(by_api.data)
    laplace_addon.deform_object(by_api, handles={"tip": lift})
    clamped = mesh_io.read_positions(by_api.data)

    np.testing.assert_allclose(mesh_io.read_positions(by_operator.data), kept, atol=1e-6)
    assert abs(kept - clamped).max() > 0.05


def test_operators_poll_false_without_an_active_mesh(addon):
    bpy.ops.object.empty_add()
    for operator in ("bind", "unbind", "deform", "reset", "apply", "add_handle"):
        assert not getattr(bpy.ops.laplace, operator).poll(), operator


def rest_z(obj):
    return mesh_io.read_point_vectors(obj.data, ".laplace_rest")[:, 2]
