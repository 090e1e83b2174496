"""The numpy OBJ reader/writer keeps the file's vertex order, text and precision."""

import numpy as np
import pytest

from laplace_addon.io import obj_text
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
        (b"", "no vertices"),
        (b"\xef\xbb\xbf", "no vertices"),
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


# Whitespace as Python's bytes.split() knows it; the OBJ spec names space and tab.
SEPARATORS = [b" ", b"\t", b"\x0c", b"\x0b", b"  ", b" \t"]


def random_obj(seed):
    """OBJ bytes with random separators, indentation, CRLF, comments and maybe a BOM,
    and the vertices and 0-based triangles a line-by-line reader finds in it."""
    rng = np.random.default_rng(seed)
    vertices = rng.normal(size=(rng.integers(3, 40), 3)) * 10.0 ** rng.integers(-5, 6)
    faces = rng.integers(0, len(vertices), size=(rng.integers(1, 30), 3))

    def separator():
        return SEPARATORS[rng.integers(len(SEPARATORS))]

    def ending():
        return b"\r\n" if rng.random() < 0.3 else b"\n"

    lines = []
    for vertex in vertices:
        if rng.random() < 0.2:
            lines.append(b"# a comment" + ending())
        indent = separator() if rng.random() < 0.2 else b""
        numbers = separator().join(repr(float(value)).encode() for value in vertex)
        lines.append(indent + b"v" + separator() + numbers + ending())
    for face in faces:
        lines.append(
            b"f" + separator() + separator().join(b"%d" % (i + 1) for i in face) + ending()
        )
    bom = b"\xef\xbb\xbf" if rng.random() < 0.5 else b""
    return bom + b"".join(lines), vertices, faces


@pytest.mark.parametrize("seed", range(40))
@pytest.mark.parametrize("block_bytes", [1, 13, 1 << 20])
def test_whitespace_bom_and_blocks_never_shift_a_vertex(seed, block_bytes, monkeypatch):
    monkeypatch.setattr(obj_text, "_BLOCK_BYTES", block_bytes)
    text, vertices, faces = random_obj(seed)
    obj = parse_obj(text)
    np.testing.assert_array_equal(obj.vertices, vertices)
    np.testing.assert_array_equal(obj.triangles(), faces)
    assert obj_with_positions(obj, obj.vertices) == text  # byte for byte, BOM included
    moved = vertices * 2.0 + 1.0
    again = parse_obj(obj_with_positions(obj, moved))
    np.testing.assert_array_equal(again.vertices, moved)
    assert again.prefix == obj.prefix


def test_a_form_feed_or_vertical_tab_separates_coordinates():
    obj = parse_obj(b"v 1\x0c2 3\nv 4 5\x0b6\nv 7 8 9\nf 1 2 3\n")
    np.testing.assert_array_equal(obj.vertices, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])


def test_a_byte_order_mark_keeps_the_first_vertex():
    obj = parse_obj(b"\xef\xbb\xbfv 1 2 3\nv 4 5 6\nv 7 8 9\nf 1 2 3\n")
    np.testing.assert_array_equal(obj.vertices, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])


@pytest.mark.parametrize("index", [b"9223372036854775808", b"-99999999999999999999999"])
def test_a_face_index_beyond_int64_is_an_obj_error(index):
    with pytest.raises(ObjError, match="does not exist"):
        parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 " + index + b"\n", "bad.obj")


@pytest.mark.slow
def test_reading_and_rewriting_take_under_five_times_the_file_in_memory():
    """tracemalloc sees numpy's buffers and Python's objects: the peak beyond the file itself."""
    import tracemalloc

    vertices, faces, _ = tube(rings=400, segments=250)  # 100k vertices, a 9 MB file
    text = obj_bytes(vertices + 1e-3, faces)
    tracemalloc.start()
    try:
        obj = parse_obj(text)
        obj_with_positions(obj, obj.vertices * 2.0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5 * len(text), peak / len(text)
