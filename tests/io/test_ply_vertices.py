"""The PLY vertex reader: every format and byte order, awkward layouts, and what it refuses."""

import numpy as np
import pytest

from laplace_addon.io.ply_vertices import PlyError, read_ply_positions

from .ply_files import ply_bytes

FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]
LAYOUTS = {
    "xyz": None,
    "double, x last, between others": [
        ("uchar", "flag"), ("double", "y"), ("float", "nx"), ("double", "z"), ("double", "x"),
    ],
    "integer coordinates": [("int", "x"), ("short", "y"), ("int", "z"), ("uchar", "red")],
}  # fmt: skip


def points(count, seed, integer=False):
    values = np.random.default_rng(seed).normal(scale=10.0, size=(count, 3))
    return np.round(values) if integer else values


@pytest.mark.parametrize("before", [0, 5])
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("file_format", FORMATS)
def test_positions_are_read_as_written(tmp_path, file_format, layout, before):
    properties = LAYOUTS[layout]
    vertices = points(50, seed=len(layout) + before, integer=layout == "integer coordinates")
    faces = np.arange(48)[:, None] + np.array([0, 1, 2])
    path = tmp_path / "mesh.ply"
    path.write_bytes(ply_bytes(vertices, faces, file_format, properties, before=before))

    read = read_ply_positions(path)

    kinds = dict((name, kind) for kind, name in properties or [("float", a) for a in "xyz"])
    stored = np.stack(
        [vertices[:, i].astype(np.float32 if kinds[a] == "float" else np.float64)
         for i, a in enumerate("xyz")], axis=1,
    )  # fmt: skip
    assert read.dtype == np.float64 and read.shape == (50, 3)
    if file_format == "ascii":  # written by repr, read back exactly
        np.testing.assert_array_equal(read, vertices)
    else:
        np.testing.assert_array_equal(read, stored)


@pytest.mark.parametrize("file_format", FORMATS)
def test_nan_and_infinity_are_kept_where_they_are(tmp_path, file_format):
    vertices = points(20, seed=1)
    vertices[3, 1], vertices[11, 2], vertices[17, 0] = np.nan, np.inf, -np.inf
    path = tmp_path / "holes.ply"
    path.write_bytes(ply_bytes(vertices, [[0, 1, 2]], file_format))

    read = read_ply_positions(path)

    assert [tuple(i) for i in np.argwhere(~np.isfinite(read))] == [(3, 1), (11, 2), (17, 0)]
    assert np.isnan(read[3, 1]) and read[11, 2] == np.inf and read[17, 0] == -np.inf


def test_crlf_lines_and_a_missing_last_newline_in_ascii(tmp_path):
    vertices = points(4, seed=2)
    text = ply_bytes(vertices, [[0, 1, 2]], "ascii").replace(b"\n", b"\r\n").rstrip(b"\r\n")
    path = tmp_path / "windows.ply"
    path.write_bytes(text)
    np.testing.assert_array_equal(read_ply_positions(path), vertices)
    # Only the vertex lines, the last one unterminated.
    path.write_bytes(ply_bytes(vertices, np.empty((0, 3), int), "ascii").rstrip(b"\n"))
    np.testing.assert_array_equal(read_ply_positions(path), vertices)


def _edit(data, old, new):
    assert old in data
    return data.replace(old, new, 1)


@pytest.mark.parametrize(
    ("file_format", "change", "message"),
    [
        ("ascii", lambda d: d[: d.index(b"end_header")], "not a PLY file"),
        ("ascii", lambda d: _edit(d, b"format ascii", b"format utf8"), "unknown PLY format"),
        ("ascii", lambda d: _edit(d, b"property float y", b"property quad y"), "header line 6"),
        ("ascii", lambda d: _edit(d, b"element vertex", b"element point"), "no vertex element"),
        ("ascii", lambda d: _edit(d, b"property float z", b"property float w"), "no z property"),
        ("ascii", lambda d: _edit(d, b"1.5", b"one"), "not a number"),
        ("ascii", lambda d: d[: d.index(b"end_header") + 40], "ends inside its vertex data"),
        ("binary_little_endian", lambda d: d[: d.index(b"end_header") + 40], "ends inside"),
        ("binary_big_endian",
         lambda d: _edit(d, b"float z\n", b"float z\nproperty list uchar int n\n"),
         "vertex element has a list property"),
    ],
)  # fmt: skip
def test_what_it_cannot_read_is_one_clear_error(tmp_path, file_format, change, message):
    vertices = np.array([[1.5, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    path = tmp_path / "bad.ply"
    path.write_bytes(change(ply_bytes(vertices, [[0, 1, 2]], file_format)))
    with pytest.raises(PlyError, match=message):
        read_ply_positions(path)


@pytest.mark.parametrize("file_format", FORMATS)
def test_a_list_element_before_the_vertices(tmp_path, file_format):
    # ASCII records are lines, so they are skipped; binary ones cannot be without a loop.
    vertices = points(4, seed=3)
    path = tmp_path / "lists_first.ply"
    path.write_bytes(ply_bytes(vertices, [[0, 1, 2]], file_format, before=2, before_lists=True))
    if file_format == "ascii":
        np.testing.assert_array_equal(read_ply_positions(path), vertices)
    else:
        with pytest.raises(PlyError, match="list properties comes before the PLY's vertices"):
            read_ply_positions(path)
