"""Block preconditioned conjugate gradients against a direct solve, and its failures."""

import re

import numpy as np
import pytest
import scipy.sparse as sp

from laplace_addon.core import conjugate_gradients, cotangent_laplacian
from laplace_addon.core.conjugate_gradients import block_pcg
from tests.meshes import grid


def poisson_system(rows=12, cols=12):
    """A grid's cotangent Laplacian with its first row of vertices held: SPD, κ in the hundreds."""
    vertices, faces = grid(rows, cols, bump=0.1)
    laplacian = cotangent_laplacian(vertices, faces)
    free = np.arange(cols, rows * cols)
    return laplacian[free][:, free].tocsr()


def jacobi(matrix):
    inverse_diagonal = 1.0 / matrix.diagonal()[:, None]
    return lambda block: inverse_diagonal * block


def test_every_column_reaches_the_tolerance_and_matches_a_direct_solve():
    matrix = poisson_system()
    rhs = np.random.default_rng(0).standard_normal((matrix.shape[0], 5))
    rhs[:, 3] *= 1e6  # columns of very different sizes each stop on their own scale
    solution, iterations = block_pcg(matrix.__matmul__, jacobi(matrix), rhs, tolerance=1e-12)
    residual = np.linalg.norm(rhs - matrix @ solution, axis=0) / np.linalg.norm(rhs, axis=0)
    assert residual.max() <= 1e-12
    expected = sp.linalg.spsolve(matrix.tocsc(), rhs)
    assert np.abs(solution - expected).max() <= 1e-9 * np.abs(expected).max()
    assert 0 < iterations < matrix.shape[0]


def test_the_block_needs_no_more_iterations_than_its_slowest_column_alone():
    matrix = poisson_system()
    rhs = np.random.default_rng(1).standard_normal((matrix.shape[0], 6))
    _, together = block_pcg(matrix.__matmul__, jacobi(matrix), rhs)
    alone = [block_pcg(matrix.__matmul__, jacobi(matrix), rhs[:, [j]])[1] for j in range(6)]
    assert together < max(alone)


def test_an_exact_start_and_a_zero_column_take_no_iterations():
    matrix = poisson_system()
    rhs = np.random.default_rng(2).standard_normal((matrix.shape[0], 2))
    exact = sp.linalg.spsolve(matrix.tocsc(), rhs)
    _, iterations = block_pcg(matrix.__matmul__, jacobi(matrix), rhs, initial=exact)
    assert iterations == 0
    rhs[:, 1] = 0.0
    solution, _ = block_pcg(matrix.__matmul__, jacobi(matrix), rhs)
    assert not solution[:, 1].any()


def test_an_exact_preconditioner_converges_in_one_iteration():
    matrix = poisson_system()
    inverse = np.linalg.inv(matrix.toarray())
    rhs = np.random.default_rng(3).standard_normal((matrix.shape[0], 3))
    _, iterations = block_pcg(matrix.__matmul__, inverse.__matmul__, rhs)
    assert iterations == 1


def test_the_iteration_cap_raises_instead_of_returning_an_unconverged_answer():
    matrix = poisson_system()
    rhs = np.ones((matrix.shape[0], 1))
    with pytest.raises(ValueError, match="did not converge in 3 iterations"):
        block_pcg(matrix.__matmul__, jacobi(matrix), rhs, max_iterations=3)


def test_an_indefinite_system_raises():
    matrix = poisson_system()
    rhs = np.ones((matrix.shape[0], 1))
    with pytest.raises(ValueError, match="not positive definite"):
        block_pcg(lambda block: -(matrix @ block), jacobi(matrix), rhs)


def test_a_solve_too_slow_for_its_budget_fails_early_when_told_what_is_attainable():
    matrix = poisson_system(40, 40)
    rhs = np.random.default_rng(3).standard_normal((matrix.shape[0], 1))
    unpreconditioned = {"tolerance": 1e-12, "max_iterations": 240}
    with pytest.raises(ValueError, match="did not converge in 240 iterations"):
        block_pcg(matrix.__matmul__, lambda block: block, rhs, **unpreconditioned)
    with pytest.raises(ValueError, match="too slowly") as failure:
        block_pcg(matrix.__matmul__, lambda block: block, rhs, attainable=1e-9, **unpreconditioned)
    spent = int(re.search(r"after (\d+) iterations", str(failure.value)).group(1))
    assert spent < 240 // 2


def test_stagnation_counts_only_below_the_attainable_accuracy():
    falling = list(np.geomspace(1.0, 1e-10, 200))
    assert not conjugate_gradients._stagnated(falling, 1e-9)
    flat = falling + [1e-10] * 60
    assert conjugate_gradients._stagnated(flat, 1e-9)
    assert not conjugate_gradients._stagnated(flat, 1e-11)  # not yet attainable: keep going
