""".blend inputs whose roles are vertex groups: the file as an artist saves it.

A scene whose only object is the mesh, groups named like the mesh's attributes,
a file saved in Edit Mode. Each run's output is compared with the engine's
result on the float32 positions Blender stores.
"""

import json

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer
from laplace_addon.io import transforms
from tests.meshes import tube

from .helpers import blender_mesh, run_cli, write_blend


def ok(result):
    assert result.returncode == 0, result.stderr
    return result


@pytest.fixture
def rings():
    """A tube (vertices, faces) and the vertex indices of its rings, bottom first."""
    vertices, faces, index = tube(rings=16, segments=10, height=4.0)
    return vertices, faces, index


def engine_result(rest, faces, anchors, handles):
    """`lse` positions for `handles`: (indices, (3, 3) linear part about their centroid, offset)."""
    rest = rest.astype(np.float32).astype(np.float64)  # as Blender stores them
    deformer = LaplacianDeformer(
        rest, faces, anchors, np.concatenate([h for h, _, _ in handles]), method="lse"
    )
    targets = [
        transforms.apply_affine(
            transforms.translation(offset) @ transforms.about(linear, rest[h].mean(axis=0)), rest[h]
        )
        for h, linear, offset in handles
    ]
    return deformer.deform(np.concatenate(targets))


@pytest.mark.parametrize("suffix", [".blend", ".ply"])
def test_a_blend_whose_only_object_is_the_mesh(tmp_path, rings, suffix):
    vertices, faces, index = rings
    scene = write_blend(
        tmp_path / "only.blend", vertices, faces, {"fixed": index[0], "tip": index[-1]},
        other_object=False,
    )  # fmt: skip
    output = tmp_path / f"out{suffix}"

    result = ok(
        run_cli(scene, "--anchors", "fixed", "--handle", "tip", "--translate", "0", "0", "1",
                "--method", "lse", "-o", output)
    )  # fmt: skip

    assert result.stderr == "" and len(result.stdout.splitlines()) == 1
    deformed, _ = blender_mesh(output, "Tube" if suffix == ".blend" else "")
    expected = engine_result(vertices, faces, index[0], [(index[-1], np.identity(3), [0, 0, 1])])
    np.testing.assert_allclose(deformed, expected, atol=1e-5)


def test_groups_named_like_attributes_are_read_as_the_groups(tmp_path, rings):
    # The mesh has a UV map 'UVMap', built-in 'position' and a face attribute 'sharp_face'.
    vertices, faces, index = rings
    groups = {"UVMap": index[0], "position": index[-1], "sharp_face": index[8]}
    scene = write_blend(tmp_path / "named.blend", vertices, faces, groups)
    output = tmp_path / "out.blend"

    result = ok(
        run_cli(scene, "--object", "Tube", "--anchors", "UVMap", "--handle", "position",
                "--rotate", "z", "40", "--handle", "sharp_face", "--scale", "0.5",
                "--method", "lse", "--json", "-o", output)
    )  # fmt: skip

    report = json.loads(result.stdout)
    assert report["anchor_vertices"] == len(index[0])
    assert report["handle_vertices"] == len(index[-1]) + len(index[8])
    expected = engine_result(
        vertices,
        faces,
        index[0],
        [
            (index[-1], transforms.rotation(transforms.axis_vector("z"), 40), [0, 0, 0]),
            (index[8], 0.5 * np.identity(3), [0, 0, 0]),
        ],
    )
    deformed, _ = blender_mesh(output, "Tube")
    np.testing.assert_allclose(deformed, expected, atol=1e-5)


@pytest.mark.parametrize("suffix", [".blend", ".ply"])
def test_a_blend_saved_in_edit_mode_is_read_as_saved(tmp_path, rings, suffix):
    # Groups filled and vertices lifted in Edit Mode: only the save's flush put them in the file.
    vertices, faces, index = rings
    lift = 0.25
    scene = write_blend(
        tmp_path / "edit.blend", vertices, faces, {"fixed": index[0], "tip": index[-1]},
        edit_lift=lift,
    )  # fmt: skip
    output = tmp_path / f"out{suffix}"

    result = ok(
        run_cli(scene, "--object", "Tube", "--anchors", "fixed", "--handle", "tip",
                "--rotate", "x", "20", "--method", "lse", "--json", "-o", output)
    )  # fmt: skip

    report = json.loads(result.stdout)
    assert (report["anchor_vertices"], report["handle_vertices"]) == (len(index[0]), len(index[-1]))
    saved = vertices + np.array([0.0, 0.0, lift])
    expected = engine_result(
        saved, faces, index[0], [(index[-1], transforms.rotation([1.0, 0.0, 0.0], 20), [0, 0, 0])]
    )
    # A .blend output left in Edit Mode would be saved with the edit mesh's (rest) positions.
    deformed, _ = blender_mesh(output, "Tube" if suffix == ".blend" else "")
    np.testing.assert_allclose(deformed, expected, atol=1e-5)
