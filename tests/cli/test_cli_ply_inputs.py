"""PLY inputs: NaN and infinity are refused (Blender's importer reads them as 0), any layout."""

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer
from laplace_addon.io import transforms
from tests.io.ply_files import ply_bytes

from .helpers import blender_mesh, run_cli
from .test_cli_run import no_files_but, ok, single_error

FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]


def motion(case):
    return ["--anchors", case["anchors"], "--handle", case["handle"], "--translate", "0", "0", "1"]


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("file_format", FORMATS)
def test_a_non_finite_coordinate_is_refused_in_one_line(tube_case, file_format, value):
    case = tube_case
    vertices = case["vertices"].copy()
    vertices[7, 1] = vertices[30, 2] = value
    broken = case["dir"] / "broken.ply"
    broken.write_bytes(ply_bytes(vertices, case["faces"], file_format))

    result = run_cli(broken, "-o", case["dir"] / "out.ply", *motion(case))

    single_error(
        result,
        1,
        f"2 of {len(vertices)} vertices have a NaN or infinite coordinate (first: vertex 7)",
    )
    no_files_but(case["dir"], "tube.obj", "anchors.txt", "handle.txt", "broken.ply")


@pytest.mark.parametrize("file_format", FORMATS)
def test_a_finite_ply_of_any_format_and_layout_is_deformed(tube_case, file_format):
    case = tube_case
    layout = [("uchar", "flag"), ("double", "z"), ("float", "nx"), ("double", "x"), ("double", "y")]
    source = case["dir"] / "in.ply"
    source.write_bytes(ply_bytes(case["vertices"], case["faces"], file_format, layout, before=3))
    output = case["dir"] / "out.ply"

    ok(run_cli(source, "-o", output, *motion(case), "--method", "lse"))

    rest = case["vertices"].astype(np.float32).astype(np.float64)  # as Blender stores them
    anchors, handle = case["index"][0], case["index"][-1]
    deformer = LaplacianDeformer(rest, case["faces"], anchors, handle, method="lse")
    expected = deformer.deform(
        transforms.apply_affine(transforms.translation([0, 0, 1]), rest[handle])
    )
    deformed, _ = blender_mesh(output)
    np.testing.assert_allclose(deformed, expected, atol=1e-5)


def test_a_layout_the_check_cannot_read_is_refused_not_passed(tube_case):
    # Valid, and Blender imports it; but its vertices cannot be located without a loop.
    case = tube_case
    source = case["dir"] / "lists_first.ply"
    source.write_bytes(
        ply_bytes(case["vertices"], case["faces"], "binary_big_endian", before=2, before_lists=True)
    )

    result = run_cli(source, "-o", case["dir"] / "out.ply", *motion(case))

    single_error(result, 1, "an element with list properties comes before the PLY's vertices")
    assert not (case["dir"] / "out.ply").exists()
