"""Every failure case of the issue: a clear message, and the mesh stays as it was."""

import bpy
import numpy as np
import pytest
from mathutils import Matrix

import laplace_addon
from laplace_addon.blender import mesh_io

from .conftest import activate, make_strip, set_up_handles


@pytest.fixture
def strip(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    activate(obj)
    return obj, empty


@pytest.fixture
def bound_moved(strip):
    """Bound, and the Empty moved once so that the mesh is deformed."""
    obj, empty = strip
    bpy.ops.laplace.bind()
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    return obj, empty


def positions(obj):
    return mesh_io.read_positions(obj.data)


def move_and_update(empty):
    empty.location.z += 0.5
    bpy.context.view_layer.update()


@pytest.mark.parametrize("operator", ["bind", "unbind", "deform", "reset", "apply"])
def test_edit_mode_is_refused(bound_moved, operator):
    obj, _ = bound_moved
    before = positions(obj)
    bpy.ops.object.mode_set(mode="EDIT")

    with pytest.raises(
        RuntimeError, match=r"Error: 'Strip' is in Edit Mode.*switch to Object Mode"
    ):
        getattr(bpy.ops.laplace, operator)()

    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_array_equal(positions(obj), before)
    assert obj.laplace_deform.is_bound


def test_live_update_in_edit_mode_writes_nothing_and_says_why(bound_moved):
    obj, empty = bound_moved
    before = positions(obj)
    bpy.ops.object.mode_set(mode="EDIT")

    move_and_update(empty)

    assert "is in Edit Mode" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), before)
    # Back in Object Mode the mesh catches up with the Empty.
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.update()
    tip = mesh_io.vertex_group_indices(obj, "tip")
    np.testing.assert_allclose(positions(obj)[tip], before[tip] + [0, 0, 0.5], atol=1e-5)
    assert obj.laplace_deform.status == ""


def test_a_live_solve_the_engine_refuses_writes_nothing_and_says_why(bound_moved, monkeypatch):
    # Such as lse's iterative solver not converging: a ValueError from the engine.
    from laplace_addon.blender import session

    obj, empty = bound_moved
    before = positions(obj)
    deformer = session.lookup_any(obj).deformer

    def refuse(*_args, **_kwargs):
        raise ValueError("conjugate gradients did not converge in 2000 iterations")

    monkeypatch.setattr(deformer, "deform_affine", refuse)
    move_and_update(empty)

    assert obj.laplace_deform.status == (
        "cannot solve 'Strip': conjugate gradients did not converge in 2000 iterations"
    )
    np.testing.assert_array_equal(positions(obj), before)


@pytest.mark.parametrize("bad", [np.nan, 1e39])
def test_a_live_result_blender_cannot_store_writes_nothing_and_says_why(
    bound_moved, monkeypatch, bad
):
    # 1e39 is finite in double precision but beyond single's, Blender's: it would be
    # stored as infinite.
    from laplace_addon.blender import session

    obj, empty = bound_moved
    before = positions(obj)
    deformer = session.lookup_any(obj).deformer
    solve = deformer.deform_affine

    def spoiled(*args, **kwargs):
        result = solve(*args, **kwargs)
        result[3, 1] = bad
        return result

    monkeypatch.setattr(deformer, "deform_affine", spoiled)
    move_and_update(empty)

    assert obj.laplace_deform.status == (
        "the solve for 'Strip' gave non-finite positions (or ones beyond single precision, "
        "Blender's); nothing written"
    )
    np.testing.assert_array_equal(positions(obj), before)


@pytest.mark.parametrize(
    ("defect", "message"),
    [
        (
            RuntimeError("index 7 is out of bounds"),
            "cannot solve 'First': internal error (RuntimeError: index 7 is out of bounds); "
            "the system console has the details",
        ),
        (MemoryError(), "cannot solve 'First': out of memory"),
    ],
)
def test_a_defect_in_one_live_solve_leaves_its_mesh_and_the_other_objects_live(
    addon, monkeypatch, capfd, defect, message
):
    from laplace_addon.blender import session

    objects = []
    for name, offset in (("First", 0.0), ("Second", 5.0)):
        obj = make_strip(name=name)
        obj.location.y = offset
        bpy.context.view_layer.update()
        empty = set_up_handles(obj)
        activate(obj)
        assert bpy.ops.laplace.bind() == {"FINISHED"}
        objects.append((obj, empty))
    (first, first_empty), (second, second_empty) = objects
    first_before, second_before = positions(first), positions(second)

    def fail(*_args, **_kwargs):
        raise defect

    monkeypatch.setattr(session.lookup_any(first).deformer, "deform_affine", fail)
    first_empty.location.z += 0.5
    second_empty.location.z += 0.5
    bpy.context.view_layer.update()  # the handler visits both

    assert first.laplace_deform.status == message
    np.testing.assert_array_equal(positions(first), first_before)
    assert second.laplace_deform.status == ""
    assert np.abs(positions(second) - second_before).max() > 0.1
    if not isinstance(defect, MemoryError):
        assert "RuntimeError: index 7 is out of bounds" in capfd.readouterr().err


def test_a_laplace_shape_key_that_became_the_basis_is_refused(strip):
    # Shape keys are supported (test_blender_shape_keys); a "Laplace" key left as the
    # reference key (its Basis deleted) cannot hold an edit relative to itself.
    obj, _ = strip
    obj.shape_key_add(name="Laplace")
    before = positions(obj)

    with pytest.raises(RuntimeError, match=r"Error: the shape key 'Laplace' of 'Strip' is its ref"):
        bpy.ops.laplace.bind()
    with pytest.raises(ValueError, match="is its reference key"):
        laplace_addon.deform_object(obj, "fixed", {"tip": Matrix.Translation((0, 0, 1))})

    np.testing.assert_array_equal(positions(obj), before)
    assert not obj.laplace_deform.is_bound
    assert [key.name for key in obj.data.shape_keys.key_blocks] == ["Laplace"]


def test_topology_change_since_bind_stops_live_and_operators(bound_moved):
    obj, empty = bound_moved
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    bpy.ops.object.mode_set(mode="OBJECT")
    obj.data.vertices[0].select = True
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.delete(type="VERT")
    bpy.ops.object.mode_set(mode="OBJECT")
    before = positions(obj)

    move_and_update(empty)

    assert "changed since its rest shape was stored" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), before)
    for operator in ("bind", "deform", "reset"):
        with pytest.raises(RuntimeError, match="Error: the vertices or faces of 'Strip' changed"):
            getattr(bpy.ops.laplace, operator)()
        np.testing.assert_array_equal(positions(obj), before)
    # Apply is the way out: the current shape becomes the rest, and binding works again.
    assert bpy.ops.laplace.apply() == {"FINISHED"}
    assert bpy.ops.laplace.bind() == {"FINISHED"}


def test_deleted_empty_stops_live_and_bind(bound_moved):
    obj, empty = bound_moved
    before = positions(obj)

    bpy.data.objects.remove(empty)
    bpy.context.view_layer.update()

    assert "handle 1 ('tip') of 'Strip' has no Empty: was it deleted?" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), before)
    with pytest.raises(RuntimeError, match=r"Error: handle 1 \('tip'\) of 'Strip' has no Empty"):
        bpy.ops.laplace.bind()
    np.testing.assert_array_equal(positions(obj), before)


@pytest.mark.parametrize("change", ["rename", "delete"])
def test_renamed_or_deleted_handle_group_stops_live_and_bind(bound_moved, change):
    obj, empty = bound_moved
    before = positions(obj)
    group = obj.vertex_groups["tip"]
    if change == "rename":
        group.name = "tip moved"
    else:
        obj.vertex_groups.remove(group)

    move_and_update(empty)

    assert "the vertex group no longer exists" in obj.laplace_deform.status
    np.testing.assert_array_equal(positions(obj), before)
    for operator in ("bind", "deform"):
        with pytest.raises(
            RuntimeError, match=r"Error: handle 1 .* the vertex group no longer exists"
        ):
            getattr(bpy.ops.laplace, operator)()
    np.testing.assert_array_equal(positions(obj), before)


def test_empty_anchor_group_is_refused(strip):
    obj, _ = strip
    obj.vertex_groups.new(name="nothing")
    obj.laplace_deform.anchor_group = "nothing"
    before = positions(obj)

    with pytest.raises(
        RuntimeError,
        match="Error: the anchor vertex group 'nothing' of 'Strip' has no vertex with a weight",
    ):
        bpy.ops.laplace.bind()
    with pytest.raises(
        RuntimeError,
        match="Error: the anchor vertex group 'nothing' of 'Strip' has no vertex with a weight",
    ):
        bpy.ops.laplace.deform()

    np.testing.assert_array_equal(positions(obj), before)
    assert ".laplace_rest" not in obj.data.attributes


@pytest.mark.parametrize(
    ("anchor_group", "message"),
    [
        ("", "no anchor vertex group chosen for 'Strip'"),
        ("gone", "'Strip' has no vertex group 'gone'"),
    ],
)
def test_missing_anchor_group_is_refused(strip, anchor_group, message):
    obj, _ = strip
    obj.laplace_deform.anchor_group = anchor_group
    before = positions(obj)

    with pytest.raises(RuntimeError, match=f"Error: {message}"):
        bpy.ops.laplace.bind()

    np.testing.assert_array_equal(positions(obj), before)


def test_no_handles_is_refused(addon):
    obj = make_strip()
    obj.laplace_deform.anchor_group = "fixed"
    activate(obj)
    before = positions(obj)

    with pytest.raises(RuntimeError, match="Error: 'Strip' has no handles: add one first"):
        bpy.ops.laplace.bind()

    np.testing.assert_array_equal(positions(obj), before)


def test_handles_sharing_vertices_are_refused(strip):
    obj, empty = strip
    second = obj.laplace_deform.handles.add()
    mesh_io.set_vertex_group(obj, "tip too", mesh_io.vertex_group_indices(obj, "tip")[:3])
    second.vertex_group = "tip too"
    second.empty = empty
    before = positions(obj)

    with pytest.raises(RuntimeError, match="Error: handle vertex groups share 3 vertices"):
        bpy.ops.laplace.bind()

    np.testing.assert_array_equal(positions(obj), before)


def test_anchor_group_overlapping_the_handle_works_and_handle_wins(strip):
    obj, empty = strip
    fixed = mesh_io.vertex_group_indices(obj, "fixed")
    tip = mesh_io.vertex_group_indices(obj, "tip")
    # As Blender's Laplacian Deform modifier wants: anchors include the handle.
    mesh_io.set_vertex_group(obj, "fixed", np.concatenate([fixed, tip]))
    rest = positions(obj)

    assert bpy.ops.laplace.bind() == {"FINISHED"}
    assert obj.laplace_deform.overlap_count == len(tip)
    move_and_update(empty)

    np.testing.assert_allclose(positions(obj)[tip], rest[tip] + [0, 0, 0.5], atol=1e-5)
    np.testing.assert_allclose(positions(obj)[fixed], rest[fixed], atol=1e-6)


def test_anchor_group_entirely_inside_the_handle_is_refused(strip):
    obj, _ = strip
    obj.laplace_deform.anchor_group = "tip"
    before = positions(obj)

    with pytest.raises(
        RuntimeError, match="Error: every vertex of the anchor group 'tip' is also in a handle"
    ):
        bpy.ops.laplace.bind()

    np.testing.assert_array_equal(positions(obj), before)


@pytest.mark.parametrize(
    ("handles", "options", "message"),
    [
        (
            {"tip": [[1, 0, 0], [0, 1, 0]]},
            {},
            r"handle 'tip' must be a 4×4 matrix, got shape \(2, 3\)",
        ),
        ({"tip": Matrix.Translation((float("nan"), 0, 0))}, {}, "handle 'tip' contains NaN"),
        ({"tip": "up"}, {}, "handle 'tip' must be a 4×4 matrix"),
        ({"nope": Matrix()}, {}, "'Strip' has no vertex group 'nope' \\(handle\\)"),
        ({}, {}, "'Strip' has no handles"),
        ({"tip": Matrix()}, {"method": "magic"}, "cannot deform 'Strip': .*method"),
        ({"tip": Matrix()}, {"iterations": 0}, "cannot deform 'Strip': max_iterations"),
    ],
)
def test_deform_object_bad_input_raises_and_writes_nothing(strip, handles, options, message):
    obj, _ = strip
    before = positions(obj)

    with pytest.raises(ValueError, match=message):
        laplace_addon.deform_object(obj, "fixed", handles, **options)

    np.testing.assert_array_equal(positions(obj), before)
    assert ".laplace_rest" not in obj.data.attributes


@pytest.mark.parametrize(
    ("add", "message"),
    [
        (bpy.ops.object.empty_add, "is an Empty object, not a mesh"),
        (bpy.ops.object.text_add, "is a Text object, not a mesh"),
    ],
)
def test_an_object_that_is_not_a_mesh_is_named_as_blender_names_it(addon, add, message):
    add()
    with pytest.raises(ValueError, match=f"'{bpy.context.object.name}' {message}"):
        laplace_addon.deform_object(bpy.context.object, "fixed", {"tip": Matrix()})


def test_zero_scale_mesh_object_is_refused(strip):
    obj, _ = strip
    before = positions(obj)
    obj.scale = (0.0, 1.0, 1.0)
    bpy.context.view_layer.update()

    with pytest.raises(RuntimeError, match=r"Error: the transform of 'Strip' is not invertible"):
        bpy.ops.laplace.bind()

    np.testing.assert_array_equal(positions(obj), before)


def test_unbind_after_a_topology_change_warns_and_keeps_the_mesh(bound_moved, capfd):
    obj, _ = bound_moved
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=1)
    bpy.ops.object.mode_set(mode="OBJECT")
    before = positions(obj)
    capfd.readouterr()

    assert bpy.ops.laplace.unbind() == {"FINISHED"}

    assert "Warning: the vertices, faces or positions of 'Strip' were edited since bind" in (
        capfd.readouterr().out
    )
    np.testing.assert_array_equal(positions(obj), before)
    assert not obj.laplace_deform.is_bound and ".laplace_rest" not in obj.data.attributes


def test_a_bind_out_of_memory_is_reported_and_changes_nothing(strip, monkeypatch):
    from laplace_addon.blender import session

    obj, _ = strip
    before = positions(obj)

    def too_large(*_args, **_kwargs):
        raise MemoryError

    monkeypatch.setattr(session.Binding, "build", too_large)
    with pytest.raises(RuntimeError, match=r"Error: cannot Bind 'Strip': out of memory"):
        bpy.ops.laplace.bind()
    assert not obj.laplace_deform.is_bound
    np.testing.assert_array_equal(positions(obj), before)
