"""ARAP's bind-time operators against the spokes energy and load written out per edge."""

import numpy as np
import pytest

from laplace_addon.core.arap_energy import ArapTerms, rest_stable_weights
from laplace_addon.core.laplacian import cotangent_edge_weights
from laplace_addon.core.rotations import from_components, rotation_from_vector, to_components
from tests.meshes import read_shared_mesh, tube


@pytest.fixture(scope="module")
def problem():
    """A tube whose bottom and top rings are fixed, a random deformation and rotations."""
    vertices, faces, index = tube(rings=12, segments=10)
    edges, weights, _ = cotangent_edge_weights(vertices, faces)
    unknown = index[2:-2].ravel()
    active = np.zeros(len(vertices), dtype=bool)
    active[edges[np.isin(edges, unknown).any(axis=1)].ravel()] = True
    rng = np.random.default_rng(0)
    positions = vertices + 0.1 * rng.normal(size=vertices.shape)
    rotations = rotation_from_vector(rng.normal(size=(active.sum(), 3)))
    terms = ArapTerms(vertices, edges, weights, active, unknown)
    return vertices, edges, weights, active, unknown, positions, rotations, terms


def half_edges(edges, weights, active):
    """Tails, heads and weights of every half-edge whose tail is active."""
    tails = np.concatenate([edges[:, 0], edges[:, 1]])
    heads = np.concatenate([edges[:, 1], edges[:, 0]])
    both = np.concatenate([weights, weights])
    kept = active[tails]
    return tails[kept], heads[kept], both[kept]


def spokes_energy(rest, positions, rotations_of, edges, weights, active):
    """Σ_{i active} Σ_j w_ij ‖(p_i − p_j) − R_i (v_i − v_j)‖², one term per half-edge."""
    tails, heads, w = half_edges(edges, weights, active)
    turned = np.einsum("eab,eb->ea", rotations_of[tails], rest[tails] - rest[heads])
    return float(w @ (((positions[tails] - positions[heads]) - turned) ** 2).sum(axis=1))


def per_vertex(active, rotations):
    """(n, 3, 3) with the active cells' rotations in place (the identity elsewhere)."""
    table = np.tile(np.eye(3), (len(active), 1, 1))
    table[active] = rotations
    return table


def test_the_covariances_are_the_cells_weighted_edge_outer_products(problem):
    rest, edges, weights, active, _, positions, _, terms = problem
    # A_i = Σ_j w_ij (p_i − p_j)(v_i − v_j)ᵀ, one term per half-edge from an active tail.
    tails, heads, w = half_edges(edges, weights, active)
    outer = w[:, None, None] * np.einsum(
        "ea,eb->eab", positions[tails] - positions[heads], rest[tails] - rest[heads]
    )
    expected = np.zeros((len(rest), 3, 3))
    np.add.at(expected, tails, outer)
    covariances = from_components(terms.covariances(positions))
    np.testing.assert_allclose(covariances, expected[active], atol=1e-13)


def test_the_energy_from_the_loads_is_the_spokes_energy(problem):
    rest, edges, weights, active, _, positions, rotations, terms = problem
    loads = terms.loads(to_components(rotations))
    expected = spokes_energy(rest, positions, per_vertex(active, rotations), edges, weights, active)
    assert terms.energy(positions, loads) == pytest.approx(expected, rel=1e-12)


def test_the_local_step_energy_is_the_spokes_energy_of_its_rotations(problem):
    rest, edges, weights, active, _, positions, _, terms = problem
    rotations, energy = terms.local_step(positions)
    matrices = from_components(rotations)
    expected = spokes_energy(rest, positions, per_vertex(active, matrices), edges, weights, active)
    assert energy == pytest.approx(expected, rel=1e-12)
    # And the rotations minimize it: the energy of any other rotations is higher.
    rng = np.random.default_rng(1)
    nudged = matrices @ rotation_from_vector(1e-2 * rng.normal(size=(len(matrices), 3)))
    higher = spokes_energy(rest, positions, per_vertex(active, nudged), edges, weights, active)
    assert higher > energy


def test_the_right_hand_side_is_the_papers_load_at_the_unknowns(problem):
    rest, edges, weights, active, unknown, _, rotations, terms = problem
    # b_i = Σ_j (w_ij / 2) (R_i + R_j)(v_i − v_j)   [Sorkine and Alexa 2007, eq. 8]
    table = per_vertex(active, rotations)
    tails, heads, w = half_edges(edges, weights, active)
    terms_per_edge = (
        0.5
        * w[:, None]
        * np.einsum("eab,eb->ea", table[tails] + table[heads], rest[tails] - rest[heads])
    )
    expected = np.zeros_like(rest)
    np.add.at(expected, tails, terms_per_edge)
    loads = terms.loads(to_components(rotations))
    np.testing.assert_allclose(terms.right_hand_side(loads), expected[unknown], atol=1e-12)


def test_rest_stable_weights_zero_the_negative_weights_of_every_indefinite_cell():
    # The definition, over every cell: A_i = Σ_j w_ij e_ij e_ijᵀ at rest.
    vertices, faces = read_shared_mesh("libigl_bunny.off")
    edges, weights, _ = cotangent_edge_weights(vertices, faces)
    tails, heads, w = half_edges(edges, weights, np.ones(len(vertices), dtype=bool))
    vectors = vertices[tails] - vertices[heads]
    covariances = np.zeros((len(vertices), 3, 3))
    np.add.at(covariances, tails, w[:, None, None] * vectors[:, :, None] * vectors[:, None, :])
    eigenvalues = np.linalg.eigvalsh(covariances)
    indefinite = eigenvalues[:, 0] < -1e-12 * np.abs(eigenvalues).max(axis=1)
    expected = weights.copy()
    expected[(indefinite[edges[:, 0]] | indefinite[edges[:, 1]]) & (weights < 0)] = 0.0
    stable = rest_stable_weights(vertices, edges, weights)
    assert (stable != weights).sum() > 0
    np.testing.assert_array_equal(stable, expected)
