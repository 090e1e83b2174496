"""mesh_io: positions, point attributes, topology signature and vertex groups."""

import bpy
import numpy as np
import pytest

from laplace_addon.blender import api, mesh_io, stored
from laplace_addon.blender.roles import ROLE_ANCHOR, ROLE_FIRST_HANDLE

from .conftest import make_strip, set_up_handles


def test_vertex_group_indices_returns_members_with_positive_weight(grid):
    group = grid.vertex_groups.new(name="tip")
    group.add([3, 7, 42], 1.0, "REPLACE")
    group.add([50], 0.25, "REPLACE")
    group.add([60], 0.0, "REPLACE")  # assigned at weight 0: not a member
    grid.vertex_groups.new(name="other").add([1, 2], 1.0, "REPLACE")

    indices = mesh_io.vertex_group_indices(grid, "tip")

    assert indices.dtype == np.int64
    np.testing.assert_array_equal(indices, [3, 7, 42, 50])
    weights = mesh_io.vertex_group_weights(grid, "tip")
    assert weights.shape == (len(grid.data.vertices),)
    assert weights[50] == pytest.approx(0.25)
    np.testing.assert_array_equal(mesh_io.vertex_group_indices(grid, "other"), [1, 2])


def test_vertex_group_reader_leaves_nothing_behind(grid):
    grid.vertex_groups.new(name="tip").add([0], 1.0, "REPLACE")
    objects, trees, modifiers = (
        len(bpy.data.objects),
        len(bpy.data.node_groups),
        len(grid.modifiers),
    )

    mesh_io.vertex_group_indices(grid, "tip")

    assert (len(bpy.data.objects), len(bpy.data.node_groups)) == (objects, trees)
    assert len(grid.modifiers) == modifiers
    assert not [a.name for a in grid.data.attributes if a.name.startswith("laplace_group")]


def test_vertex_group_reader_ignores_the_objects_modifiers(grid):
    # A topology-changing modifier on the object must not shift the indices.
    grid.modifiers.new("subdivide", "SUBSURF")
    grid.vertex_groups.new(name="tip").add([5, 6], 1.0, "REPLACE")

    np.testing.assert_array_equal(mesh_io.vertex_group_indices(grid, "tip"), [5, 6])


def test_several_vertex_groups_in_one_evaluation(grid):
    grid.vertex_groups.new(name="a").add([0, 1], 1.0, "REPLACE")
    grid.vertex_groups.new(name="b").add([2], 0.5, "REPLACE")
    grid.vertex_groups.new(name="c")

    a, b, c = mesh_io.vertex_groups_indices(grid, ["a", "b", "c"])

    np.testing.assert_array_equal(a, [0, 1])
    np.testing.assert_array_equal(b, [2])
    assert len(c) == 0


def test_empty_vertex_group_gives_no_indices(grid):
    grid.vertex_groups.new(name="nothing")
    assert len(mesh_io.vertex_group_indices(grid, "nothing")) == 0


def test_missing_vertex_group_raises_key_error_naming_it(grid):
    with pytest.raises(KeyError, match="no vertex group 'missing'"):
        mesh_io.vertex_group_indices(grid, "missing")


def test_groups_of_an_object_that_is_not_a_mesh_raise_type_error_naming_its_kind(empty_scene):
    bpy.ops.object.empty_add()
    with pytest.raises(TypeError, match="is an Empty object, not a mesh"):
        mesh_io.vertex_group_indices(bpy.context.object, "fixed")


# Names that are also attributes of the grid: built-in ones, its UV map, a face flag.
ATTRIBUTE_NAMES = ["position", "UVMap", "sharp_face", ".corner_vert"]


def test_groups_named_like_attributes_are_read_as_the_groups(grid):
    mesh = grid.data
    if "sharp_face" not in mesh.attributes:
        mesh.attributes.new("sharp_face", "BOOLEAN", "FACE")
    assert all(name in mesh.attributes for name in ATTRIBUTE_NAMES)
    members = {name: np.arange(number, 121, 17) for number, name in enumerate(ATTRIBUTE_NAMES)}
    for name, indices in members.items():
        grid.vertex_groups.new(name=name).add(indices.tolist(), 1.0, "REPLACE")
    grid.vertex_groups["UVMap"].add([100], 0.5, "REPLACE")

    read = mesh_io.vertex_groups_indices(grid, ATTRIBUTE_NAMES)

    for name, indices in zip(ATTRIBUTE_NAMES, read, strict=True):
        expected = np.union1d(members[name], [100] if name == "UVMap" else [])
        np.testing.assert_array_equal(indices, expected, err_msg=name)
    weights = mesh_io.vertex_group_weights(grid, "UVMap")
    assert weights[100] == np.float32(0.5) and weights[0] == 0.0


def test_groups_read_in_edit_mode_are_the_object_mode_data(grid):
    grid.vertex_groups.new(name="tip").add([3, 7], 1.0, "REPLACE")
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        np.testing.assert_array_equal(mesh_io.vertex_group_indices(grid, "tip"), [3, 7])
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


def test_reading_groups_of_a_scenes_only_object_leaves_the_view_layer_whole(empty_scene):
    # A helper object linked and removed again left a dangling view-layer entry.
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4)
    only = bpy.context.object
    mesh_io.set_vertex_group(only, "tip", [1, 2])

    np.testing.assert_array_equal(mesh_io.vertex_group_indices(only, "tip"), [1, 2])

    assert list(bpy.context.view_layer.objects) == [only]
    assert list(bpy.data.objects) == [only]


def test_bind_anchors_only_the_members_of_a_group_named_like_an_attribute(addon):
    strip = make_strip()
    assert "UVMap" in strip.data.attributes and "position" in strip.data.attributes
    fixed = mesh_io.vertex_group_indices(strip, "fixed")
    tip = mesh_io.vertex_group_indices(strip, "tip")
    set_up_handles(strip, method="lse")
    strip.vertex_groups["fixed"].name = "UVMap"
    strip.vertex_groups["tip"].name = "position"
    settings = strip.laplace_deform
    settings.anchor_group = "UVMap"
    settings.handles[0].vertex_group = "position"

    report = api.bind(strip)

    assert report["unknowns"] == len(strip.data.vertices) - len(fixed) - len(tip)
    roles = stored.read(strip).roles
    np.testing.assert_array_equal(np.flatnonzero(roles == ROLE_ANCHOR), fixed)
    np.testing.assert_array_equal(np.flatnonzero(roles == ROLE_FIRST_HANDLE), tip)


def test_set_vertex_group_creates_then_replaces_membership(grid):
    mesh_io.set_vertex_group(grid, "handle", np.array([4, 9, 11]))
    np.testing.assert_array_equal(mesh_io.vertex_group_indices(grid, "handle"), [4, 9, 11])

    mesh_io.set_vertex_group(grid, "handle", [1, 2])
    np.testing.assert_array_equal(mesh_io.vertex_group_indices(grid, "handle"), [1, 2])


def test_positions_round_trip_through_the_position_attribute(grid):
    positions = mesh_io.read_positions(grid.data)
    moved = positions + np.array([0.0, 0.0, 0.5])

    mesh_io.write_positions(grid.data, moved)

    np.testing.assert_allclose(mesh_io.read_positions(grid.data), moved, atol=1e-6)
    assert grid.data.vertices[0].co.z == pytest.approx(0.5)
    count = len(grid.data.vertices)
    with pytest.raises(ValueError, match=f"positions for 2 vertices given to a mesh of {count}"):
        mesh_io.write_positions(grid.data, np.zeros((2, 3)))


def test_point_attributes_round_trip_and_hidden_names(grid):
    count = len(grid.data.vertices)
    values = np.arange(3 * count, dtype=np.float64).reshape(count, 3)
    roles = np.arange(count) % 3

    mesh_io.write_point_vectors(grid.data, ".laplace_rest", values)
    mesh_io.write_point_ints(grid.data, ".laplace_role", roles)

    np.testing.assert_array_equal(mesh_io.read_point_vectors(grid.data, ".laplace_rest"), values)
    np.testing.assert_array_equal(mesh_io.read_point_ints(grid.data, ".laplace_role"), roles)
    assert mesh_io.read_point_ints(grid.data, ".laplace_rest") is None  # wrong type
    mesh_io.remove_attribute(grid.data, ".laplace_rest")
    assert mesh_io.read_point_vectors(grid.data, ".laplace_rest") is None


def test_loop_triangles_split_quads(grid):
    triangles = mesh_io.loop_triangles(grid.data)
    assert triangles.shape == (2 * len(grid.data.polygons), 3)
    assert triangles.min() == 0 and triangles.max() == len(grid.data.vertices) - 1


def test_topology_signature_changes_with_topology_not_positions(grid):
    before = mesh_io.topology_signature(grid.data)
    mesh_io.write_positions(grid.data, mesh_io.read_positions(grid.data) * 2.0)
    assert mesh_io.topology_signature(grid.data) == before

    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.quads_convert_to_tris()
    bpy.ops.object.mode_set(mode="OBJECT")
    assert mesh_io.topology_signature(grid.data) != before


def test_topology_signature_and_positions_read_the_same_in_edit_mode(grid):
    signature, positions = mesh_io.topology_signature(grid.data), mesh_io.read_positions(grid.data)
    bpy.ops.object.mode_set(mode="EDIT")
    assert ".corner_vert" not in grid.data.attributes  # the fallback path is the one tested
    assert mesh_io.topology_signature(grid.data) == signature
    np.testing.assert_array_equal(mesh_io.read_positions(grid.data), positions)


@pytest.mark.parametrize("count", [0, 1, 2, 7, 3000])
def test_positions_signature_changes_with_any_one_coordinate(count):
    values = np.random.default_rng(count).random(count).astype(np.float32)
    signature = mesh_io.positions_signature(values)
    # The float64 the engine hands over signs as the float32 Blender stores.
    assert mesh_io.positions_signature(values.astype(np.float64)) == signature
    for index in range(count):
        changed = values.copy()
        changed[index] = np.nextafter(changed[index], np.float32(2.0))
        assert mesh_io.positions_signature(changed) != signature
    assert mesh_io.positions_signature(np.zeros(count + 1, np.float32)) != signature
