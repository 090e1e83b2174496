"""Closest rotations (ARAP's local step) and the rotation-vector maps."""

import numpy as np
import pytest

from laplace_addon.core import rotations as rotations_module
from laplace_addon.core.rotations import (
    closest_rotation_components,
    closest_rotations,
    exact_closest_rotations,
    from_components,
    refine_rotations,
    rotation_from_vector,
    to_components,
    vector_from_rotation,
)


def objective(rotations, matrices):
    return np.einsum("nab,nab->n", rotations, matrices)


def random_matrices(count=2000, seed=0):
    rng = np.random.default_rng(seed)
    matrices = rng.normal(size=(count, 3, 3))
    matrices[: count // 10, :, 2] = 0.0  # rank 2, as for a flat 1-ring
    matrices[count // 10 : count // 5] *= -1.0  # negative determinant: the reflection case
    return matrices


def test_exact_rotations_are_proper_and_optimal():
    matrices = random_matrices()
    rotations = exact_closest_rotations(matrices)
    np.testing.assert_allclose(rotations @ np.swapaxes(rotations, 1, 2) - np.eye(3), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)
    # No rotation does better: compare with many random ones.
    rng = np.random.default_rng(1)
    for _ in range(20):
        other = rotation_from_vector(rng.normal(size=(len(matrices), 3)))
        assert (objective(other, matrices) <= objective(rotations, matrices) + 1e-12).all()


def test_newton_rotations_match_the_svd_from_a_cold_start():
    matrices = random_matrices()
    rotations = closest_rotations(matrices)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        objective(rotations, matrices), objective(exact_closest_rotations(matrices), matrices),
        atol=1e-12,
    )  # fmt: skip


def refined(matrices, start, **keywords):
    """``refine_rotations`` over every block from (n, 3, 3) `start`: (n, 3, 3), all pending."""
    rotations = to_components(start)
    pending = list(refine_rotations(to_components(matrices), rotations, **keywords))
    return from_components(rotations), np.concatenate(pending)


def test_a_warm_start_converges_in_two_newton_steps():
    matrices = random_matrices()
    exact = exact_closest_rotations(matrices)
    rng = np.random.default_rng(2)
    warm = exact @ rotation_from_vector(1e-3 * rng.normal(size=(len(matrices), 3)))
    rotations, pending = refined(matrices, warm, max_steps=2)
    assert len(pending) == 0
    np.testing.assert_allclose(
        objective(rotations, matrices), objective(exact, matrices), atol=1e-12
    )


def test_refinement_never_ends_worse_than_its_start():
    matrices = random_matrices()
    rng = np.random.default_rng(3)
    start = rotation_from_vector(rng.normal(size=(len(matrices), 3)) * 2.0)
    rotations, _ = refined(matrices, start, max_steps=1)
    assert (objective(rotations, matrices) >= objective(start, matrices) - 1e-12).all()
    np.testing.assert_allclose(rotations @ np.swapaxes(rotations, 1, 2) - np.eye(3), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)


def test_rotation_vectors_round_trip_at_every_angle_including_pi():
    rng = np.random.default_rng(4)
    axes = rng.normal(size=(500, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 497), [0.0, 1e-9, np.pi]])
    vectors = axes * angles[:, None]
    rotations = rotation_from_vector(vectors)
    np.testing.assert_allclose(rotations @ np.swapaxes(rotations, 1, 2) - np.eye(3), 0, atol=1e-12)
    back = rotation_from_vector(vector_from_rotation(rotations))
    np.testing.assert_allclose(back, rotations, atol=1e-12)
    np.testing.assert_allclose(vector_from_rotation(rotations[:-1]), vectors[:-1], atol=1e-10)


def test_a_half_turn_is_found_from_the_identity():
    # The identity is a critical point of tr(Rᵀ A) for A = R_π S (B = A symmetric),
    # where a Newton step is zero: it must not be taken for the answer.
    half_turn = np.diag([-1.0, -1.0, 1.0])
    matrices = (half_turn @ np.diag([1.0, 2.0, 0.0]))[None]
    np.testing.assert_allclose(closest_rotations(matrices)[0], half_turn, atol=1e-12)


def test_blocks_cover_every_column_with_its_own_warm_start(monkeypatch):
    # Blocks of 300 over 2000 matrices, the last one short: each column must be
    # refined from its own start and land at the SVD's optimum.
    monkeypatch.setattr(rotations_module, "_BLOCK", 300)
    matrices = random_matrices()
    exact = exact_closest_rotations(matrices)
    rng = np.random.default_rng(5)
    warm = exact @ rotation_from_vector(1e-2 * rng.normal(size=(len(matrices), 3)))
    rotations = from_components(
        closest_rotation_components(to_components(matrices), to_components(warm))
    )
    np.testing.assert_allclose(rotations, exact, atol=1e-9)


def test_near_degenerate_and_reflected_matrices_get_the_svd_rotation():
    # Rank 2 up to 1e-9 (a nearly flat 1-ring), with and without a reflection:
    # the closest rotation then flips the smallest singular direction.
    rng = np.random.default_rng(6)
    u = exact_closest_rotations(rng.normal(size=(500, 3, 3)))
    v = exact_closest_rotations(rng.normal(size=(500, 3, 3)))
    singular = np.stack([rng.uniform(1, 2, 500), rng.uniform(0.5, 1, 500), np.full(500, 1e-9)], 1)
    singular[250:, 2] *= -1.0
    matrices = u * singular[:, None, :] @ np.swapaxes(v, 1, 2)
    exact = exact_closest_rotations(matrices)
    rotations = closest_rotations(matrices)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        objective(rotations, matrices), objective(exact, matrices), atol=1e-12
    )
    np.testing.assert_allclose(rotations, exact, atol=1e-6)


def test_components_round_trip_row_major_entries():
    matrices = np.arange(18.0).reshape(2, 3, 3)
    components = to_components(matrices)
    assert components.shape == (9, 2) and components[3 * 1 + 2, 1] == matrices[1, 1, 2]
    np.testing.assert_array_equal(from_components(components), matrices)


def test_a_loose_step_tolerance_stops_after_one_step_with_a_quadratic_error():
    # ARAP's local step: from a warm start 1e-3 rad off, one Newton step is taken
    # and leaves an error of order (1e-3)², never a worse objective.
    matrices = random_matrices()
    exact = exact_closest_rotations(matrices)
    rng = np.random.default_rng(7)
    warm = exact @ rotation_from_vector(1e-3 * rng.normal(size=(len(matrices), 3)))
    rotations, pending = refined(matrices, warm, max_steps=1, step_tolerance=1e-2)
    assert len(pending) == 0
    assert (objective(rotations, matrices) >= objective(warm, matrices) - 1e-12).all()
    gap = objective(exact, matrices) - objective(rotations, matrices)
    assert gap.max() <= 1e-6 * np.abs(matrices).max()
    _, strict_pending = refined(matrices, warm, max_steps=1)
    assert len(strict_pending) > 0, "the default tolerance asks for a second step here"


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_trace_zero_half_turns_and_mirrors_of_planar_cells_get_the_svd_rotation():
    # A planar cell's covariance turned half a turn about an axis in its plane (or
    # mirrored) has tr B = 0 from the identity; a rounding-sized antisymmetric part
    # made the fallback step 1e280 and the SVD then failed on the overflow.
    rng = np.random.default_rng(5)
    planar = np.diag([1.0, 1.0, 0.0])
    cases = [np.diag([1.0, -1.0, 0.0]), np.diag([-1.0, 1.0, 0.0]), np.diag([1.0, 1.0, -2.0])]
    matrices = np.array([case + 1e-17 * rng.normal(size=(3, 3)) for case in cases] * 30)
    matrices[::3] = matrices[::3] @ planar
    exact = exact_closest_rotations(matrices)
    found = closest_rotations(matrices)
    assert np.isfinite(found).all()
    np.testing.assert_allclose(objective(found, matrices), objective(exact, matrices), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(found), 1.0, atol=1e-12)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1e150, 1e300])
def test_closest_rotations_depend_on_the_direction_of_a_only(scale):
    matrices = random_matrices(200, seed=8)
    np.testing.assert_allclose(
        closest_rotations(scale * matrices), closest_rotations(matrices), atol=1e-12
    )
    np.testing.assert_array_equal(
        closest_rotations(np.zeros((4, 3, 3))), np.tile(np.eye(3), (4, 1, 1))
    )
