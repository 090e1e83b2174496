"""Readers of .sel, .def and index files: exact roles, and one clear error per bad file."""

import numpy as np
import pytest

from laplace_addon.io.selection_files import SelectionError, read_def, read_indices, read_sel
from tests.meshes import shared_mesh_path as shared_mesh


def test_sel_roles(tmp_path):
    path = tmp_path / "a.sel"
    path.write_text("# per vertex status\n# 6 vertices\n0\n1\n2\n2\n0\n1\n")
    selection = read_sel(path, 6)
    np.testing.assert_array_equal(selection.anchors, [0, 4])
    np.testing.assert_array_equal(selection.region, [1, 2, 3, 5])
    np.testing.assert_array_equal(selection.handle, [2, 3])


@pytest.mark.parametrize(
    ("body", "count", "message"),
    [
        ("0\n1\n2\n", 4, "3 labels for a mesh of 4 vertices"),
        ("0\n3\n2\n", 3, "label 3 at vertex 1 is not 0, 1 or 2"),
        ("0\n1\n1\n", 3, "no handle vertex"),
        ("0\nx\n2\n", 3, "not a number"),
    ],
)
def test_bad_sel(tmp_path, body, count, message):
    path = tmp_path / "bad.sel"
    path.write_text("# comment\n" + body)
    with pytest.raises(SelectionError, match=message):
        read_sel(path, count)


def test_def_matrix(tmp_path):
    path = tmp_path / "m.def"
    path.write_text("# 4x4\n1 0 0 5\n0 1 0 6\n0 0 1 7\n0 0 0 1\n")
    np.testing.assert_array_equal(read_def(path)[:3, 3], [5, 6, 7])


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", "12 numbers, expected 16"),
        ("1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "NaN"),
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n1 0 0 1\n", "last row must be 0 0 0 1"),
    ],
)
def test_bad_def(tmp_path, body, message):
    path = tmp_path / "bad.def"
    path.write_text(body)
    with pytest.raises(SelectionError, match=message):
        read_def(path)


def test_index_file_with_comments_blanks_and_repeats(tmp_path):
    path = tmp_path / "i.txt"
    path.write_text("# handle\n7\n\n3  # tip\n7\n")
    np.testing.assert_array_equal(read_indices(path, 10), [3, 7])


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("# only a comment\n", "lists no vertex"),
        ("1\n10\n", "vertex 10 does not exist"),
        ("-1\n", "vertex -1 does not exist"),
        ("1.5\n", "not a whole number"),
        ("1e20\n", "not a whole number"),
        ("3.0\n", "not a whole number"),
        ("99999999999999999999\n", "beyond any mesh"),
        ("one\n", "not a whole number"),
    ],
)
def test_bad_index_file(tmp_path, body, message):
    path = tmp_path / "bad.txt"
    path.write_text(body)
    with pytest.raises(SelectionError, match=message):
        read_indices(path, 10)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(SelectionError, match=r"cannot read .*absent\.sel"):
        read_sel(tmp_path / "absent.sel", 3)


def test_botsch_sorkine_bar_files():
    selection = read_sel(shared_mesh("botsch08_bar.sel"), 6084)
    assert (len(selection.anchors), len(selection.region), len(selection.handle)) == (
        382,
        5702,
        580,
    )
    matrix = read_def(shared_mesh("botsch08_bar.def"))
    # The bar's handle turns by 135° about z.
    np.testing.assert_allclose(np.degrees(np.arctan2(matrix[1, 0], matrix[0, 0])), 135, atol=1e-4)
