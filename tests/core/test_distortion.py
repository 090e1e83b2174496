"""Per-vertex distortion: zero for rigid motions, the known value for simple strains."""

import numpy as np
import pytest

from laplace_addon.core.distortion import summary, vertex_distortion
from laplace_addon.core.rotations import rotation_from_vector
from tests.meshes import tube


@pytest.fixture
def mesh():
    vertices, triangles, _ = tube(rings=9, segments=12)
    return vertices, triangles


@pytest.mark.parametrize("kind", ["stretch", "arap"])
def test_a_rigid_motion_has_no_distortion(mesh, kind):
    vertices, triangles = mesh
    rotation = rotation_from_vector(np.array([[0.3, -1.1, 2.0]]))[0]
    moved = vertices @ rotation.T + [5.0, -2.0, 7.0]
    values = vertex_distortion(vertices, moved, triangles, kind)
    assert values.shape == (len(vertices),)
    np.testing.assert_allclose(values, 0.0, atol=1e-12)


def test_a_uniform_scale_stretches_every_edge_by_its_factor(mesh):
    vertices, triangles = mesh
    values = vertex_distortion(vertices, 1.25 * vertices, triangles, "stretch")
    np.testing.assert_allclose(values, 0.25, rtol=1e-12)


def test_the_arap_cell_energy_of_a_uniform_scale(mesh):
    # min_R Σ w ‖σe − Re‖² / Σ w ‖e‖² = (σ − 1)², attained at R = I.
    vertices, triangles = mesh
    values = vertex_distortion(vertices, 1.5 * vertices, triangles, "arap")
    np.testing.assert_allclose(values, 0.25, rtol=1e-9)


def test_the_arap_measure_sees_shear_that_keeps_some_lengths(mesh):
    vertices, triangles = mesh
    sheared = vertices.copy()
    sheared[:, 0] += 0.4 * vertices[:, 2]
    stretch = vertex_distortion(vertices, sheared, triangles, "stretch")
    arap = vertex_distortion(vertices, sheared, triangles, "arap")
    assert (arap > 1e-3).all()
    assert (stretch >= 0).all() and stretch.max() > 0


def test_distortion_is_local_to_what_moved(mesh):
    vertices, triangles = mesh
    moved = vertices.copy()
    moved[0] += [0.0, 0.0, 0.5]
    values = vertex_distortion(vertices, moved, triangles, "arap")
    touched = np.unique(triangles[(triangles == 0).any(axis=1)])
    assert (values[touched] > 0).all()
    untouched = np.setdiff1d(np.arange(len(vertices)), touched)
    np.testing.assert_allclose(values[untouched], 0.0, atol=1e-12)


def test_vertices_in_no_triangle_and_bad_input():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]])
    triangles = np.array([[0, 1, 2]])
    for kind in ("stretch", "arap"):
        values = vertex_distortion(vertices, 2 * vertices, triangles, kind)
        assert values[3] == 0.0
    with pytest.raises(ValueError, match="distortion"):
        vertex_distortion(vertices, vertices, triangles, "angle")
    with pytest.raises(ValueError, match="must both be"):
        vertex_distortion(vertices, vertices[:3], triangles)


def test_summary():
    assert summary(np.array([0.0, 0.1, 0.5])) == {"mean": pytest.approx(0.2), "max": 0.5}
    assert summary(np.empty(0)) == {"mean": 0.0, "max": 0.0}
