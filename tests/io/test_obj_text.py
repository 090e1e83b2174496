"""The numpy OBJ reader/writer keeps the file's vertex order, text and precision."""

import numpy as np
import pytest

from laplace_addon.io.obj_text import ObjError, fan_triangles, obj_with_positions, parse_obj
from tests.meshes import obj_bytes, tube
from tests.meshes import shared_mesh_path as shared_mesh

ODD_FILE = (
    b"# header\n"
    b"mtllib a.mtl\n"
    b"v 1 2 3 0.5 0.25 0.125\r\n"  # colour tail and a CRLF ending
    b"vt 0 0\n"
    b"v 4 5 6\n"
    b"  v 7 8 9\n"  # leading blanks
    b"v 0.1 0.2 0.3\n"  # used by no face: must keep index 3
    b"vn 0 0 1\n"
    b"o part\n"
    b"f 1/1/1 2//1 -2\n"  # -2: the second-to-last vertex defined so far (index 2)
    b"usemtl red\n"
    b"f 1 2 3 4"  # a quad, and no newline at the end
)


def test_every_vertex_in_file_order_with_negative_and_slashed_indices():
    obj = parse_obj(ODD_FILE)
    np.testing.assert_array_equal(obj.vertices, [[1, 2, 3], [4, 5, 6], [7, 8, 9], [0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(obj.polygon_sizes, [3, 4])
    np.testing.assert_array_equal(obj.polygon_corners, [0, 1, 2, 0, 1, 2, 3])
    np.testing.assert_array_equal(obj.triangles(), [[0, 1, 2], [0, 1, 2], [0, 2, 3]])


def test_rewrite_changes_only_moved_coordinates_and_drops_stale_normals():
    obj = parse_obj(ODD_FILE)
    moved = obj.vertices.copy()
    moved[0] += 0.5
    moved[2] = [1 / 3, -2e-9, 1e6]
    text = obj_with_positions(obj, moved)
    lines = text.split(b"\n")
    assert lines[2] == b"v 1.5 2.5 3.5 0.5 0.25 0.125\r"  # the tail (colour, "\r") is kept
    assert lines[4] == b"v 4 5 6"  # unmoved vertices keep their exact text
    assert b"vn " not in text
    assert b"f 1/1 2 -2" in text and b"usemtl red" in text and b"o part" in text
    again = parse_obj(text)
    np.testing.assert_array_equal(again.vertices, moved)  # float64 survives the text
    np.testing.assert_array_equal(again.polygon_corners, obj.polygon_corners)


def test_unmoved_rewrite_is_byte_identical():
    vertices, faces, _ = tube(rings=5, segments=6)
    text = obj_bytes(vertices, faces)
    obj = parse_obj(text)
    assert obj_with_positions(obj, obj.vertices) == text


def test_fan_triangles_of_mixed_polygons():
    triangles = fan_triangles(np.array([5, 6, 7, 0, 1, 2, 3, 4]), np.array([3, 5]))
    np.testing.assert_array_equal(triangles, [[5, 6, 7], [0, 1, 2], [0, 2, 3], [0, 3, 4]])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"# nothing\n", "no vertices"),
        (b"v 1 2\nf 1 1 1\n", "line 1: a vertex needs three coordinates"),
        (b"v 1 2 x\n", "not a number"),
        (
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
            "line 4: a face uses a vertex that",
        ),
        (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "does not exist"),
        (b"v 0 0 0\nv 1 0 0\nf 1 2\n", "at least three corners"),
        (b"v 0 0 0\nf a b c\n", "not a vertex index"),
        (b"\x00\x01binary", "binary"),
    ],
)
def test_malformed_files_name_the_problem(text, message):
    with pytest.raises(ObjError, match=message):
        parse_obj(text, "bad.obj")


def test_unused_vertices_of_a_real_scan_keep_their_index():
    """stanford-bunny.obj has 1,113 vertices in no face, which Blender's importer drops."""
    path = shared_mesh("stanford-bunny.obj")
    from laplace_addon.io.obj_text import read_obj

    obj = read_obj(path)
    lines = path.read_bytes().split(b"\n")
    expected = np.array([line.split()[1:4] for line in lines if line.startswith(b"v ")], float)
    np.testing.assert_array_equal(obj.vertices, expected)
    used = np.unique(obj.polygon_corners)
    assert len(obj.vertices) - len(used) == 1113
