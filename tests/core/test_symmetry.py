"""Mirror symmetry: the vertex map, mirrored handle motions, and symmetric solutions."""

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer
from laplace_addon.core.symmetry import (
    asymmetry,
    find_mirror,
    mirrored_handles,
    mirrored_transforms,
    reflect,
    symmetrized,
    symmetrized_keeping,
)
from tests.meshes import grid, rotation


@pytest.fixture
def plate():
    """A bumpy 13 × 13 grid centred on x = 0, symmetric across X in shape and connectivity."""
    vertices, triangles = grid(rows=13, cols=13, size=2.0)
    vertices[:, 0] -= 1.0
    vertices[:, 2] = 0.1 * np.cos(2 * vertices[:, 0]) * np.sin(3 * vertices[:, 1])
    # Each row's triangles split its quads along one diagonal: not mirror-symmetric.
    # Flip the diagonals of the x < 0 half so the connectivity mirrors too.
    return vertices, _mirrored_connectivity(vertices, triangles)


def _mirrored_connectivity(vertices, triangles):
    mirror = find_mirror(vertices, "X")
    right = vertices[triangles].mean(axis=1)[:, 0] > 0
    kept = triangles[right]
    return np.concatenate([kept, mirror.indices[kept][:, ::-1]])


def test_the_mirror_map_is_an_involution_with_exact_gaps(plate):
    vertices, _ = plate
    mirror = find_mirror(vertices, "X")
    n = len(vertices)
    np.testing.assert_array_equal(mirror.indices[mirror.indices], np.arange(n))
    np.testing.assert_allclose(vertices[mirror.indices], reflect(vertices, 0), atol=1e-12)
    assert mirror.largest_gap < 1e-12
    on_plane = np.abs(vertices[:, 0]) < 1e-12
    np.testing.assert_array_equal(mirror.indices[on_plane], np.flatnonzero(on_plane))


def test_an_asymmetric_mesh_is_refused_with_the_first_vertex(plate):
    vertices, _ = plate
    lopsided = vertices.copy()
    lopsided[5, 1] += 0.05
    with pytest.raises(ValueError, match="not symmetric across X"):
        find_mirror(lopsided, "X")
    with pytest.raises(ValueError, match="not symmetric across Y"):
        find_mirror(vertices + np.array([0, 0.3, 0]), "Y")
    with pytest.raises(ValueError, match="axis"):
        find_mirror(vertices, "W")


def test_duplicate_vertices_make_the_mirror_ambiguous(plate):
    vertices, _ = plate
    doubled = np.concatenate([vertices, vertices[:1]])
    with pytest.raises(ValueError, match="ambiguous"):
        find_mirror(doubled, "X")


def test_mirrored_handles_add_only_new_images(plate):
    vertices, _ = plate
    mirror = find_mirror(vertices, "X")
    right_tip = np.flatnonzero((vertices[:, 0] > 0.5) & (vertices[:, 1] > 1.5))
    on_plane = np.flatnonzero((np.abs(vertices[:, 0]) < 1e-12) & (vertices[:, 1] < 0.2))
    handles = np.concatenate([right_tip, on_plane])
    groups = np.concatenate([np.zeros(len(right_tip), int), np.ones(len(on_plane), int)])
    extra, extra_groups = mirrored_handles(mirror, handles, groups)
    np.testing.assert_array_equal(np.sort(extra), np.sort(mirror.indices[right_tip]))
    assert (extra_groups == 0).all()


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_a_mirrored_edit_is_symmetric_to_rounding(plate, method):
    vertices, triangles = plate
    mirror = find_mirror(vertices, "X")
    anchors = np.flatnonzero(vertices[:, 1] < 0.2)
    handle = np.flatnonzero((vertices[:, 0] > 0.4) & (vertices[:, 1] > 1.6))
    extra, extra_groups = mirrored_handles(mirror, handle, np.zeros(len(handle), int))
    handles = np.concatenate([handle, extra])
    groups = np.concatenate([np.zeros(len(handle), int), extra_groups + 1])
    motion = np.eye(4)
    motion[:3, :3] = rotation([0, 1, 0], 25) @ rotation([1, 0, 0], -30)
    motion[:3, 3] = [0.2, 0.1, 0.4]
    transforms = np.stack([motion, mirrored_transforms(mirror, motion[None])[0]])
    deformer = LaplacianDeformer(
        vertices, triangles, anchors, handles, method=method, affine_groups=groups
    )
    result = deformer.deform_affine(transforms)
    assert asymmetry(mirror, vertices) < 1e-12
    assert asymmetry(mirror, result) < 1e-9 * np.ptp(vertices, axis=0).max()
    exact = symmetrized(mirror, result)
    assert asymmetry(mirror, exact) < 1e-14
    np.testing.assert_allclose(exact, result, atol=1e-9)


def test_symmetrized_keeping_leaves_the_kept_vertices_and_makes_the_rest_symmetric():
    # A plate with a triangulation that does not mirror (every quad split the same way):
    # the edit is only nearly symmetric, and the projection makes it symmetric.
    vertices, triangles = grid(rows=9, cols=9, size=2.0)
    vertices[:, 0] -= 1.0
    mirror = find_mirror(vertices, "X")
    anchors = np.flatnonzero(vertices[:, 1] < 0.2)
    handle = np.flatnonzero((vertices[:, 0] > 0.4) & (vertices[:, 1] > 1.6))
    extra, extra_groups = mirrored_handles(mirror, handle, np.zeros(len(handle), int))
    handles = np.concatenate([handle, extra])
    motion = np.eye(4)
    motion[:3, :3] = rotation([0, 1, 0], 25)
    motion[:3, 3] = [0.2, 0.1, 0.4]
    transforms = np.stack([motion, mirrored_transforms(mirror, motion[None])[0]])
    deformer = LaplacianDeformer(
        vertices,
        triangles,
        anchors,
        handles,
        method="lse",
        affine_groups=np.concatenate([np.zeros(len(handle), int), extra_groups + 1]),
    )
    result = deformer.deform_affine(transforms)
    assert asymmetry(mirror, result) > 1e-3  # the triangulation shows

    kept = np.zeros(len(vertices), dtype=bool)
    kept[anchors] = kept[handles] = True
    projected = symmetrized_keeping(mirror, result, kept)

    np.testing.assert_array_equal(projected[kept], result[kept])
    assert asymmetry(mirror, projected) < 1e-14
    # A free vertex whose partner is kept takes the partner's mirror image.
    lonely = np.array([3])
    only_partner = np.zeros(len(vertices), dtype=bool)
    only_partner[mirror.indices[lonely]] = True
    moved = symmetrized_keeping(mirror, result, only_partner)
    np.testing.assert_allclose(moved[lonely], reflect(result[mirror.indices[lonely]], 0))
