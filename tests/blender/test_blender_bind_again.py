"""Bind again on a bound, posed object: handles keep their poses, new ones start where shown."""

import bpy
import numpy as np
import pytest
from mathutils import Euler

from laplace_addon.blender import mesh_io, poses, stored
from laplace_addon.core.rigid_fit import rigid_fit

from .conftest import activate, add_empty, make_strip, set_up_handles


@pytest.fixture
def posed(bound_lse_strip):
    """``bound_lse_strip`` with its tip lifted and turned; (obj, Empty)."""
    obj, empty = bound_lse_strip
    empty.location.z += 1.0
    empty.rotation_euler.x = 0.4
    bpy.context.view_layer.update()
    return obj, empty


def add_middle_handle(obj):
    """A second handle on the vertices across the middle of the strip, as Add Handle makes it."""
    shown = mesh_io.read_positions(obj.data)
    along = stored.rest_positions(obj)[:, 0]
    middle = np.flatnonzero(np.isclose(along, along[np.argmin(np.abs(along))]))
    mesh_io.set_vertex_group(obj, "middle", middle)
    empty = add_empty("Strip middle", shown[middle].mean(axis=0).tolist())
    handle = obj.laplace_deform.handles.add()
    handle.vertex_group = "middle"
    handle.empty = empty
    poses.record_reference(obj, handle)
    return handle, middle


def test_bind_again_keeps_the_pose_and_the_reference(posed):
    obj, empty = posed
    shown = mesh_io.read_positions(obj.data)
    reference = np.array(obj.laplace_deform.handles[0].bind_matrix)
    rest = stored.rest_positions(obj)
    assert np.abs(shown - rest).max() > 0.5, "the strip is posed"

    assert bpy.ops.laplace.bind() == {"FINISHED"}

    np.testing.assert_allclose(mesh_io.read_positions(obj.data), shown, atol=1e-5)
    np.testing.assert_array_equal(np.array(obj.laplace_deform.handles[0].bind_matrix), reference)
    # Reset still means the rest shape with the Empty where it was at the first Bind.
    assert bpy.ops.laplace.reset() == {"FINISHED"}
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-6)
    np.testing.assert_allclose(np.array(empty.rotation_euler), 0.0, atol=1e-6)


def test_a_handle_added_mid_pose_holds_its_vertices_where_they_are_shown(posed):
    obj, _ = posed
    shown = mesh_io.read_positions(obj.data)
    rest = stored.rest_positions(obj)
    handle, middle = add_middle_handle(obj)

    assert bpy.ops.laplace.bind() == {"FINISHED"}

    fit = rigid_fit(rest[middle], shown[middle])
    held = rest[middle] @ fit[:3, :3].T + fit[:3, 3]
    after = mesh_io.read_positions(obj.data)
    np.testing.assert_allclose(after[middle], held, atol=1e-5)
    assert np.abs(held - shown[middle]).max() < 0.05, "a near-rigid patch: the fit is close"
    assert np.abs(after - shown).max() < 0.05, "the shape did not jump back to rest"
    # Its Empty drives those vertices from there.
    handle.empty.location.y += 0.5
    bpy.context.view_layer.update()
    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[middle], held + np.array([0.0, 0.5, 0.0]), atol=1e-5
    )


def test_a_first_bind_takes_the_empties_where_they_are(addon):
    obj = make_strip()
    empty = set_up_handles(obj, method="lse")
    empty.location.z += 1.0
    empty.rotation_euler = Euler((0.3, 0.0, 0.0))
    bpy.context.view_layer.update()
    rest = mesh_io.read_positions(obj.data)
    activate(obj)

    assert bpy.ops.laplace.bind() == {"FINISHED"}

    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), rest)
    pose = poses.local_matrix(obj, empty).ravel()
    np.testing.assert_array_equal(np.array(obj.laplace_deform.handles[0].bind_matrix), pose)


def test_a_handle_given_another_empty_stops_live_until_bind(posed):
    obj, empty = posed
    other = add_empty("Other", list(empty.location))
    obj.laplace_deform.handles[0].empty = other
    shown = mesh_io.read_positions(obj.data)

    other.location.z += 1.0
    bpy.context.view_layer.update()

    assert "follows 'Other' but followed 'Strip tip' at bind" in obj.laplace_deform.status
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), shown)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    assert obj.laplace_deform.status == ""
    # The new Empty's pose stands for the tip where it is shown (a rigid image of its rest).
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), shown, atol=1e-5)
    other.location.z -= 1.0
    bpy.context.view_layer.update()
    tip = mesh_io.vertex_group_indices(obj, "tip")
    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[tip], shown[tip] - np.array([0.0, 0.0, 1.0]), atol=1e-5
    )


def test_a_binding_saved_before_empties_were_recorded_keeps_its_reference(posed):
    obj, empty = posed
    empty.scale = (1.5, 1.5, 1.5)  # a pose no rigid fit could stand in for
    bpy.context.view_layer.update()
    handle = obj.laplace_deform.handles[0]
    handle.bound_empty, handle.bound_empty_recorded = None, False
    shown, reference = mesh_io.read_positions(obj.data), np.array(handle.bind_matrix)

    assert bpy.ops.laplace.bind() == {"FINISHED"}

    np.testing.assert_array_equal(np.array(handle.bind_matrix), reference)
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), shown, atol=1e-5)


def test_a_deleted_bound_empty_replaced_by_another_stops_live_until_bind(posed):
    obj, empty = posed
    shown = mesh_io.read_positions(obj.data)
    bpy.data.objects.remove(empty)
    other = add_empty("Other", [2.0, 0.0, 1.0])
    obj.laplace_deform.handles[0].empty = other

    other.location.z += 0.5
    bpy.context.view_layer.update()

    assert "follows 'Other' but followed an object since deleted" in obj.laplace_deform.status
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), shown)


def test_reset_after_a_handle_added_mid_pose_on_an_unevenly_scaled_object(addon):
    obj = make_strip()
    obj.scale = (1.0, 3.0, 1.0)
    obj.rotation_euler = Euler((0.0, 0.0, 0.7))
    bpy.context.view_layer.update()
    empty = set_up_handles(obj, method="lse")
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    empty.location.z += 1.0
    empty.rotation_euler.x = 0.5
    bpy.context.view_layer.update()
    handle, _ = add_middle_handle(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    reference = np.array(obj.matrix_world) @ np.array(handle.bind_matrix).reshape(4, 4)

    assert bpy.ops.laplace.reset() == {"FINISHED"}
    bpy.context.view_layer.update()

    # The reference is a pose an Empty can take (no shear), so Reset puts it there exactly.
    np.testing.assert_allclose(np.array(handle.empty.matrix_world), reference, atol=1e-5)
    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data), stored.rest_positions(obj), atol=1e-5
    )


def test_bind_after_a_deform_keeps_the_deformed_shape(addon):
    obj = make_strip()
    empty = set_up_handles(obj, method="lse")
    activate(obj)
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    assert bpy.ops.laplace.deform() == {"FINISHED"}
    deformed = mesh_io.read_positions(obj.data)

    assert bpy.ops.laplace.bind() == {"FINISHED"}

    np.testing.assert_allclose(mesh_io.read_positions(obj.data), deformed, atol=1e-5)


def test_bind_again_out_of_memory_for_the_pose_stays_bound_and_says_why(posed, monkeypatch):
    from laplace_addon.blender import session

    obj, _ = posed

    def too_large(*_args, **_kwargs):
        raise MemoryError

    monkeypatch.setattr(session.Binding, "solve", too_large)
    assert bpy.ops.laplace.bind() == {"FINISHED"}  # bound; the pose's solve did not fit
    assert obj.laplace_deform.is_bound
    assert obj.laplace_deform.status == "cannot solve 'Strip': out of memory"
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), stored.rest_positions(obj))
