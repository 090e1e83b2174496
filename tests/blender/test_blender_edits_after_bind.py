"""Edits made to a bound object behind Laplace's back: positions moved in Edit Mode or by
Apply Scale, handles regrouped, objects renamed, a degenerate Empty. Each is refused with
a message, and no edit of the user's is overwritten."""

import bmesh
import bpy
import numpy as np
import pytest

from laplace_addon.blender import lifecycle, mesh_io, session
from laplace_addon.blender.api import DeformError

from .conftest import activate, make_strip, set_up_handles


def positions(obj):
    return mesh_io.read_positions(obj.data)


def update():
    bpy.context.view_layer.update()


@pytest.fixture
def bound(bound_strip):
    """Bound, and the Empty moved once so that the mesh is deformed."""
    obj, empty = bound_strip
    empty.location.z += 0.5
    update()
    return obj, empty


def move_free_vertices_in_edit_mode(obj, offset):
    bpy.ops.object.mode_set(mode="EDIT")
    edit = bmesh.from_edit_mesh(obj.data)
    edit.verts.ensure_lookup_table()
    moved = [vertex.index for vertex in edit.verts if abs(vertex.co.x) < 0.5]
    for index in moved:
        edit.verts[index].co.y += offset
    bmesh.update_edit_mesh(obj.data)
    bpy.ops.object.mode_set(mode="OBJECT")
    update()
    return np.array(moved)


def test_positions_edited_in_edit_mode_stop_live_and_are_kept(bound):
    obj, empty = bound
    moved = move_free_vertices_in_edit_mode(obj, 0.3)
    edited = positions(obj)

    empty.location.z += 0.2
    update()

    assert "were changed outside Laplace" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), edited)
    assert len(moved) > 0
    for operator in ("bind", "reset", "deform"):
        with pytest.raises(RuntimeError, match="were changed outside Laplace"):
            getattr(bpy.ops.laplace, operator)()
        np.testing.assert_array_equal(positions(obj), edited)


def test_unbind_after_a_position_edit_keeps_the_mesh(bound, capfd):
    obj, _ = bound
    move_free_vertices_in_edit_mode(obj, 0.3)
    edited = positions(obj)

    assert bpy.ops.laplace.unbind() == {"FINISHED"}

    assert "positions of 'Strip' were edited since bind" in capfd.readouterr().out
    np.testing.assert_array_equal(positions(obj), edited)
    assert not obj.laplace_deform.is_bound


def test_apply_keeps_the_edit_as_the_new_rest_and_binds_again(bound):
    obj, empty = bound
    moved = move_free_vertices_in_edit_mode(obj, 0.3)
    edited = positions(obj)

    assert bpy.ops.laplace.apply() == {"FINISHED"}
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    np.testing.assert_array_equal(positions(obj), edited)
    empty.location.z += 0.2
    update()

    assert obj.laplace_deform.status == ""
    tip = mesh_io.vertex_group_indices(obj, "tip")
    np.testing.assert_allclose(positions(obj)[tip], edited[tip] + [0, 0, 0.2], atol=1e-5)
    # The edit is now part of the rest shape the solve preserves, not flattened away.
    assert np.abs(positions(obj)[moved, 1] - edited[moved, 1]).max() < 0.1


def test_apply_scale_after_bind_stops_live_instead_of_shrinking_the_mesh(addon):
    obj = make_strip()
    obj.scale = (2.0, 2.0, 2.0)
    update()
    empty = set_up_handles(obj)
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    bpy.ops.object.transform_apply(location=False, rotation=False, scale=True)
    update()
    applied = positions(obj)

    empty.location.z += 0.001
    update()

    assert "were changed outside Laplace" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), applied)


@pytest.mark.parametrize("cause", ["load", "settings change"])
def test_a_rebind_refuses_positions_changed_behind_laplaces_back(bound, cause):
    # Written without an update, so no geometry update tells Laplace: with a settings
    # change the topology is still trusted, and only the rebind's own check sees it.
    obj, _ = bound
    edited = positions(obj)
    edited[:, 2] += 0.1
    obj.data.attributes["position"].data.foreach_set("vector", edited.astype(np.float32).ravel())
    if cause == "load":
        session.clear()  # as loading the file, undo and redo do
    else:
        obj.laplace_deform.method = "naive"

    with pytest.raises(DeformError, match="were changed outside Laplace"):
        lifecycle.current_binding(obj)
    np.testing.assert_allclose(positions(obj), edited, atol=1e-6)


def test_a_live_write_is_not_mistaken_for_an_edit(bound):
    # The positions Laplace writes itself (bind, every live solve, reset) are recognised.
    obj, empty = bound
    for _ in range(3):
        empty.location.z += 0.1
        update()
    assert obj.laplace_deform.status == ""
    assert bpy.ops.laplace.reset() == {"FINISHED"}
    update()
    empty.location.z += 0.1
    update()
    assert obj.laplace_deform.status == ""


def test_a_handle_pointed_at_another_group_stops_live(bound):
    obj, empty = bound
    x = positions(obj)[:, 0]
    middle = np.flatnonzero(np.abs(x - x[np.argmin(np.abs(x))]) < 1e-6)
    mesh_io.set_vertex_group(obj, "mid", middle)
    before = positions(obj)

    obj.laplace_deform.handles[0].vertex_group = "mid"
    empty.location.z += 1.0
    update()

    assert "handle 1 of 'Strip' is 'mid' but was 'tip' at bind: Bind again" in (
        obj.laplace_deform.status
    )
    np.testing.assert_array_equal(positions(obj), before)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    update()
    assert obj.laplace_deform.status == ""


def test_a_handle_added_in_place_of_a_removed_one_stops_live(bound):
    obj, empty = bound
    before = positions(obj)
    settings = obj.laplace_deform
    settings.handles.remove(0)
    handle = settings.handles.add()
    handle.vertex_group, handle.empty = "tip", empty

    empty.location.z += 1.0
    update()

    assert "was no handle at bind: Bind again" in settings.status
    np.testing.assert_array_equal(positions(obj), before)


def test_a_degenerate_empty_is_refused_at_bind(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)
    empty.scale = (0.0, 0.0, 0.0)
    update()
    before = positions(obj)

    with pytest.raises(RuntimeError, match=r"transform of 'Strip tip' is not invertible"):
        bpy.ops.laplace.bind()

    assert not obj.laplace_deform.is_bound
    np.testing.assert_array_equal(positions(obj), before)


def test_leaving_edit_mode_clears_its_status(bound):
    obj, _ = bound
    bpy.ops.object.mode_set(mode="EDIT")
    update()
    assert "is in Edit Mode" in obj.laplace_deform.status

    bpy.ops.object.mode_set(mode="OBJECT")
    update()

    assert obj.laplace_deform.status == ""


def test_renamed_objects_keep_their_own_bindings(addon):
    # Same topology, different rest shapes; the second takes the first one's name.
    first = make_strip("Strip")
    flat = positions(first)
    first_empty = set_up_handles(first, "naive")
    activate(first)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    second = make_strip("Other")
    bent = positions(second)
    bent[:, 2] += 0.3 * bent[:, 0] ** 2
    mesh_io.write_positions(second.data, bent)
    second_empty = set_up_handles(second, "naive")
    activate(second)
    assert bpy.ops.laplace.bind() == {"FINISHED"}

    first.name, second.name = "Strip_old", "Strip"
    second_empty.location.z += 0.01
    first_empty.location.z += 0.01
    update()

    # Each follows a 0.01 nudge from its own rest shape (not the other's, 1.2 away).
    assert np.abs(positions(second) - bent).max() == pytest.approx(0.01, abs=1e-5)
    assert np.abs(positions(first) - flat).max() == pytest.approx(0.01, abs=1e-5)
