"""Scenes a working artist makes: hidden or excluded Empties, linked duplicates, swapped
meshes, groups edited after Bind, Empties that follow their own mesh, deleted Empties,
library overrides. Each is refused or stops Live with a message, and nothing is written."""

import bmesh
import bpy
import numpy as np
import pytest

from laplace_addon.blender import mesh_io, scheduler, session

from .conftest import activate, make_strip, select_in_edit_mode, set_up_handles


def positions(obj):
    return mesh_io.read_positions(obj.data)


def update():
    bpy.context.view_layer.update()


# Library overrides --------------------------------------------------------------


def test_a_mesh_linked_from_a_library_is_refused_and_untouched(addon, tmp_path):
    obj = make_strip()
    set_up_handles(obj)
    library_path = str(tmp_path / "library.blend")
    bpy.ops.wm.save_as_mainfile(filepath=library_path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(library_path, link=True) as (_source, target):
        target.objects = ["Strip"]
    linked = target.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    obj = linked.override_create(remap_local_usages=True)
    update()
    assert obj.override_library is not None and obj.data.library is not None
    before = positions(obj)
    activate(obj)

    for operator in ("bind", "reset", "deform"):
        with pytest.raises(RuntimeError, match=r"linked from the library .*make it local"):
            getattr(bpy.ops.laplace, operator)()
        np.testing.assert_array_equal(positions(obj), before)
    assert not obj.laplace_deform.is_bound


# Objects that are not evaluated --------------------------------------------------


def hide_in_viewports(empty):
    empty.hide_viewport = True


def exclude_collection(empty):
    collection = bpy.data.collections.new("Excluded")
    bpy.context.scene.collection.children.link(collection)
    collection.objects.link(empty)
    bpy.context.scene.collection.objects.unlink(empty)
    bpy.context.view_layer.layer_collection.children["Excluded"].exclude = True


def disable_a_parent_collection(empty):
    outer = bpy.data.collections.new("Rig")
    inner = bpy.data.collections.new("Controls")
    bpy.context.scene.collection.children.link(outer)
    outer.children.link(inner)
    inner.objects.link(empty)
    bpy.context.scene.collection.objects.unlink(empty)
    outer.hide_viewport = True  # disables everything nested in it


def move_to_another_scene(empty):
    other = bpy.data.scenes.new("Other")
    other.collection.objects.link(empty)
    bpy.context.scene.collection.objects.unlink(empty)


def reopen(tmp_path, *objects):
    """Save and reopen the file; the objects of the same names in it."""
    names = [obj.name for obj in objects]
    path = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    return [bpy.data.objects[name] for name in names]


NOT_EVALUATED = [
    hide_in_viewports,
    exclude_collection,
    disable_a_parent_collection,
    move_to_another_scene,
]


@pytest.mark.parametrize("hide", NOT_EVALUATED, ids=lambda hide: hide.__name__)
def test_bind_refuses_an_empty_that_is_not_evaluated(addon, hide, tmp_path):
    obj = make_strip()
    empty = set_up_handles(obj)
    hide(empty)
    obj, empty = reopen(tmp_path, obj, empty)
    before = positions(obj)
    activate(obj)

    with pytest.raises(RuntimeError, match=f"Empty '{empty.name}' .* is hidden or excluded"):
        bpy.ops.laplace.bind()

    np.testing.assert_array_equal(positions(obj), before)
    assert not obj.laplace_deform.is_bound


@pytest.mark.parametrize("hide", NOT_EVALUATED, ids=lambda hide: hide.__name__)
def test_a_bound_empty_not_evaluated_after_reopening_stops_live(bound_strip, hide, tmp_path):
    obj, empty = bound_strip
    empty.location.z += 0.5
    update()
    deformed = positions(obj)
    hide(empty)
    obj, empty = reopen(tmp_path, obj, empty)

    obj.update_tag()  # any update of the scene
    update()

    assert "is hidden or excluded" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), deformed)
    activate(obj)
    for operator in ("reset", "deform"):
        with pytest.raises(RuntimeError, match="is hidden or excluded"):
            getattr(bpy.ops.laplace, operator)()
    np.testing.assert_array_equal(positions(obj), deformed)


def test_a_mesh_disabled_in_viewports_gets_nothing_written(bound_strip, tmp_path):
    obj, empty = bound_strip
    obj.hide_viewport = True
    obj, empty = reopen(tmp_path, obj, empty)
    before = positions(obj)

    empty.location.z += 0.5
    update()

    assert f"'{obj.name}' is hidden or excluded" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), before)
    obj.hide_viewport = False
    update()
    assert not obj.laplace_deform.status
    assert not np.allclose(positions(obj), before)


# Deleted Empties -------------------------------------------------------------------


def test_an_empty_deleted_with_x_stops_live_and_is_let_go(bound_strip, tmp_path):
    obj, empty = bound_strip
    name = empty.name
    activate(empty)
    assert bpy.ops.object.delete() == {"FINISHED"}
    before = positions(obj)

    obj.update_tag()
    update()

    status = obj.laplace_deform.status
    assert "handle 1 ('tip') of 'Strip' has no Empty: was it deleted?" in status
    np.testing.assert_array_equal(positions(obj), before)
    handle = obj.laplace_deform.handles[0]
    assert handle.empty is None and handle.bound_empty is None
    (obj,) = reopen(tmp_path, obj)
    assert name not in bpy.data.objects  # not saved as an orphan


# Empties that follow their own mesh -------------------------------------------------


def vertex_parent(empty, obj):
    tip = mesh_io.vertex_group_indices(obj, "tip")
    world = empty.matrix_world.copy()
    empty.parent = obj
    empty.parent_type = "VERTEX"
    empty.parent_vertices[0] = int(tip[0])
    update()
    empty.matrix_world = world


def copy_location_of_group(empty, obj):
    constraint = empty.constraints.new("COPY_LOCATION")
    constraint.target = obj
    constraint.subtarget = "tip"


def through_another_empty(empty, obj):
    middle = bpy.data.objects.new("Middle", None)
    bpy.context.scene.collection.objects.link(middle)
    vertex_parent(middle, obj)
    constraint = empty.constraints.new("COPY_LOCATION")
    constraint.target = middle


FOLLOWING = [vertex_parent, copy_location_of_group, through_another_empty]


@pytest.mark.parametrize("follow", FOLLOWING, ids=lambda follow: follow.__name__)
def test_bind_refuses_an_empty_that_follows_its_mesh(addon, follow):
    obj = make_strip()
    empty = set_up_handles(obj)
    follow(empty, obj)
    update()
    before = positions(obj)
    activate(obj)

    with pytest.raises(RuntimeError, match=f"'{empty.name}' .* follows the vertices of 'Strip'"):
        bpy.ops.laplace.bind()

    np.testing.assert_array_equal(positions(obj), before)


@pytest.mark.parametrize("follow", FOLLOWING, ids=lambda follow: follow.__name__)
def test_live_stops_when_an_empty_starts_following_its_mesh(bound_strip, follow):
    obj, empty = bound_strip
    follow(empty, obj)
    update()
    first = positions(obj)
    for _ in range(3):  # each update would have solved again, the mesh drifting
        obj.update_tag()
        update()

    assert "follows the vertices of 'Strip'" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), first)


# Linked duplicates -------------------------------------------------------------------


def linked_duplicate(obj):
    activate(obj)
    bpy.ops.object.duplicate(linked=True)
    copy = bpy.context.object
    assert copy.data == obj.data
    return copy


def test_bind_refuses_a_mesh_shared_by_linked_duplicates(addon):
    obj = make_strip()
    set_up_handles(obj)
    copy = linked_duplicate(obj)
    before = positions(obj)
    activate(obj)

    with pytest.raises(RuntimeError, match=f"also used by '{copy.name}' .*Make Single User"):
        bpy.ops.laplace.bind()
    np.testing.assert_array_equal(positions(obj), before)


def test_linked_duplicates_of_a_bound_mesh_stop_live_and_unbind_together(bound_strip, capfd):
    obj, empty = bound_strip
    copy = linked_duplicate(obj)
    copy.location.x += 5.0
    update()
    before = positions(obj)

    empty.location.z += 0.5
    update()

    np.testing.assert_array_equal(positions(obj), before)  # neither pulls the shared mesh
    for each in (obj, copy):
        assert "linked duplicates" in each.laplace_deform.status
    activate(copy)
    assert bpy.ops.laplace.unbind() == {"FINISHED"}
    assert f"also unbound, as they share this mesh (linked duplicates): '{obj.name}'" in (
        capfd.readouterr().out
    )
    assert not obj.laplace_deform.is_bound and not copy.laplace_deform.is_bound


def test_a_linked_duplicate_made_single_user_keeps_its_own_rest_shape(bound_strip):
    obj, empty = bound_strip
    rest = positions(obj)
    copy = linked_duplicate(obj)
    activate(copy)
    bpy.ops.object.make_single_user(object=True, obdata=True)
    assert copy.data != obj.data
    activate(copy)
    assert bpy.ops.laplace.unbind() == {"FINISHED"}

    empty.location.z += 0.5
    update()

    assert obj.laplace_deform.is_bound and not obj.laplace_deform.status
    assert not np.allclose(positions(obj), rest)
    activate(obj)
    assert bpy.ops.laplace.reset() == {"FINISHED"}
    np.testing.assert_array_equal(positions(obj), rest)


# Another mesh swapped in ---------------------------------------------------------------


def test_another_mesh_swapped_in_stops_live_and_keeps_its_shape(bound_strip):
    obj, empty = bound_strip
    other = make_strip("Other", width=6)  # the same topology, three times as wide
    swapped = other.data
    bpy.data.objects.remove(other)
    shape = mesh_io.read_positions(swapped)

    obj.data = swapped
    empty.location.z += 0.5
    update()

    assert "holds no stored binding" in obj.laplace_deform.status
    assert "Bind again" in obj.laplace_deform.status
    np.testing.assert_array_equal(mesh_io.read_positions(swapped), shape)


# Group membership changed after Bind --------------------------------------------------


def assign_in_edit_mode(obj, group_name, indices):
    select_in_edit_mode(obj, indices)
    obj.vertex_groups.active_index = obj.vertex_groups[group_name].index
    bpy.ops.object.vertex_group_assign()
    bpy.ops.object.mode_set(mode="OBJECT")


@pytest.mark.parametrize("reload", [False, True], ids=["live", "after reopening"])
def test_vertices_assigned_to_a_handle_group_after_bind_stop_live(bound_strip, reload, tmp_path):
    obj, empty = bound_strip
    x = positions(obj)[:, 0]
    assign_in_edit_mode(obj, "tip", np.flatnonzero(np.abs(x - 1.0) < 0.1))
    update()
    if reload:
        obj, empty = reopen(tmp_path, obj, empty)
    before = positions(obj)

    empty.location.z += 0.5
    update()

    assert "vertex groups of 'Strip' changed since it was bound" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), before)


# Add Handle stays in Edit Mode ----------------------------------------------------------


def test_add_handle_never_leaves_edit_mode(addon):
    """Leaving and re-entering Edit Mode is what crashes Blender 4.3's undo after it;
    a round trip rebuilds the edit mesh, so a BMesh of the edit mesh would die with it."""
    obj = make_strip()
    activate(obj)
    tool_settings = bpy.context.scene.tool_settings
    tool_settings.vertex_group_weight = 0.25  # the user's Assign weight, kept
    tip = mesh_io.vertex_group_indices(obj, "tip")
    select_in_edit_mode(obj, tip)
    edit_mesh = bmesh.from_edit_mesh(obj.data)

    assert bpy.ops.laplace.add_handle() == {"FINISHED"}

    assert len(edit_mesh.verts) == len(obj.data.vertices)  # still the same edit mesh
    assert tool_settings.vertex_group_weight == 0.25
    bpy.ops.object.mode_set(mode="OBJECT")
    group = obj.laplace_deform.handles[0].vertex_group
    np.testing.assert_array_equal(mesh_io.vertex_group_indices(obj, group), tip)
    np.testing.assert_array_equal(mesh_io.vertex_group_weights(obj, group)[tip], 1.0)


# Small meshes, small moves --------------------------------------------------------------


def test_a_small_move_of_a_small_mesh_is_solved(addon):
    obj = make_strip(length=0.004, width=0.002)  # 4 mm long, in metres
    empty = set_up_handles(obj, method="lse")
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    tip = mesh_io.vertex_group_indices(obj, "tip")
    rest = positions(obj)

    empty.location.z += 2e-6  # 2 µm, 1/2000 of the mesh's size
    update()

    np.testing.assert_allclose(positions(obj)[tip, 2] - rest[tip, 2], 2e-6, rtol=1e-2)


# What updates visit, what the session keeps ------------------------------------------


def test_updates_visit_only_the_bound_objects(bound_strip, monkeypatch):
    obj, empty = bound_strip
    for number in range(50):
        other = bpy.data.objects.new(f"Other {number}", bpy.data.meshes.new(f"Other {number}"))
        bpy.context.scene.collection.objects.link(other)
    update()
    visited = []
    is_live = scheduler.is_live

    def counted(each):
        visited.append(each.name)
        return is_live(each)

    monkeypatch.setattr(scheduler, "is_live", counted)

    empty.location.z += 0.5
    update()

    assert visited == [obj.name]
    assert obj.laplace_deform.last_iterations > 0  # and it solved


def test_a_deleted_bound_object_drops_its_factorization(bound_strip):
    obj, empty = bound_strip
    uid = obj.session_uid
    assert session.lookup_any(obj) is not None
    activate(obj)
    assert bpy.ops.object.delete() == {"FINISHED"}

    empty.location.z += 0.5
    update()

    assert uid not in session._bindings


# Reset with two handles on one Empty ---------------------------------------------------


def test_reset_refuses_two_handles_sharing_an_empty_with_different_references(bound_strip):
    obj, empty = bound_strip
    empty.location.z += 0.5
    update()
    x = positions(obj)[:, 0]
    mesh_io.set_vertex_group(obj, "middle", np.flatnonzero(np.abs(x - 0.154) < 0.05))
    handle = obj.laplace_deform.handles.add()
    handle.vertex_group, handle.empty = "middle", empty
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}  # the new handle's reference holds the pose
    before = positions(obj)

    with pytest.raises(RuntimeError, match="share the Empty 'Strip tip' with different reference"):
        bpy.ops.laplace.reset()

    np.testing.assert_array_equal(positions(obj), before)


# Messages that say what is wrong --------------------------------------------------------


def test_a_group_whose_members_all_weigh_zero_is_not_called_empty(addon):
    obj = make_strip()
    set_up_handles(obj)
    mesh_io.set_vertex_group(obj, "fixed", mesh_io.vertex_group_indices(obj, "fixed"), weight=0.0)
    activate(obj)

    with pytest.raises(
        RuntimeError, match="'fixed' of 'Strip' has no vertex with a weight above 0"
    ):
        bpy.ops.laplace.bind()


def test_bind_after_joining_a_bound_mesh_into_a_never_bound_one_says_so(bound_strip):
    bound, _ = bound_strip
    other = make_strip("Other")
    other.location.y += 5.0
    for each in bpy.context.view_layer.objects:
        each.select_set(each in (bound, other))
    bpy.context.view_layer.objects.active = other
    assert bpy.ops.object.join() == {"FINISHED"}
    set_up_handles(other)
    activate(other)

    with pytest.raises(RuntimeError, match="carries a Laplace rest shape it never stored"):
        bpy.ops.laplace.bind()
    assert bpy.ops.laplace.unbind() == {"FINISHED"}
    assert bpy.ops.laplace.bind() == {"FINISHED"}


def test_edit_mode_on_a_bound_mesh_is_a_note_not_an_error(bound_strip, capfd):
    obj, empty = bound_strip
    capfd.readouterr()
    activate(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    empty.location.z += 0.5
    update()

    settings = obj.laplace_deform
    assert "is in Edit Mode: Live waits" in settings.status and settings.status_is_note
    assert "Laplace:" not in capfd.readouterr().out  # nothing printed to the console
