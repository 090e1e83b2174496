""".blend inputs whose roles are vertex groups: the file as an artist saves it.

A scene whose only object is the mesh, groups named like the mesh's attributes,
a file saved in Edit Mode. Each run's output is compared with the engine's
result on the float32 positions Blender stores.
"""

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
