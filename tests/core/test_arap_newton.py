"""Newton–CG for ARAP (arap_newton.py): the Hessian product and the trust-region CG."""

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, arap_newton
from laplace_addon.core.arap_newton import converging, steihaug_cg_pieces
from laplace_addon.core.pieces import finished
from tests.meshes import tube, twisted_targets


def twisted_part_way(constraints):
    """A solver part-way through a 120° twist: rotations far from the identity."""
    vertices, faces, index = tube(rings=20, segments=12, height=6.0)
    deformer = LaplacianDeformer(vertices, faces, index[0], index[-1], constraints=constraints)
    solver = deformer._solver
    targets = (twisted_targets(vertices, index[-1], degrees=120) - deformer._origin) / (
        deformer._unit
    )
    displacement, _, _ = finished(solver._lbfgs(solver._start(targets, False), 5))
    return solver, targets, displacement


@pytest.fixture(scope="module")
def bent():
    return twisted_part_way("hard")


def exact_gradient(solver, targets, displacement):
    """A quarter of the gradient of E(V′) = min_R E(V′, R), rotations refined to rounding."""
    rotations, _ = solver._local_step(targets, displacement, None, 1e-14)
    rotations, _ = solver._local_step(targets, displacement, rotations, 1e-14)
    return solver._gradient(targets, displacement, solver.terms.loads(rotations)), rotations


def test_hessian_product_matches_finite_differences_of_the_gradient(bent):
    solver, targets, displacement = bent
    _, rotations = exact_gradient(solver, targets, displacement)
    finished(solver.hessian.at_pieces(solver._positions(targets, displacement), rotations))
    direction = np.random.default_rng(1).standard_normal(displacement.shape)
    product = finished(solver.hessian.apply_pieces(direction))
    step = 1e-5
    difference = (
        exact_gradient(solver, targets, displacement + step * direction)[0]
        - exact_gradient(solver, targets, displacement - step * direction)[0]
    ) / (2 * step)
    assert np.linalg.norm(product - difference) <= 1e-6 * np.linalg.norm(difference)
    # The rotations' part is what Newton adds to the global step's matrix: not negligible.
    frozen = solver.system.matrix @ direction
    assert np.linalg.norm(frozen - difference) >= 1e-2 * np.linalg.norm(difference)


def exact_energy(solver, targets, displacement):
    """E(V′) = min_R E(V′, R) (with the soft penalty), rotations refined to rounding."""
    rotations, _ = solver._local_step(targets, displacement, None, 1e-14)
    return solver._local_step(targets, displacement, rotations, 1e-14)[1]


@pytest.mark.parametrize("constraints", ["hard", "soft"])
def test_the_energy_compared_has_four_times_the_gradient_and_hessian_iterated_on(constraints):
    # The line searches' sufficient decrease and the trust region's model (E's
    # gradient 4g, Hessian 4H) are only right if the energy they compare is the
    # function whose quarter gradient the iterations drive to zero: soft
    # constraints included, whose penalty the global step weighs against ½E.
    solver, targets, displacement = twisted_part_way(constraints)
    gradient, rotations = exact_gradient(solver, targets, displacement)
    finished(solver.hessian.at_pieces(solver._positions(targets, displacement), rotations))
    direction = np.random.default_rng(2).standard_normal(displacement.shape)
    direction /= np.linalg.norm(direction)
    step = 1e-4
    energies = [
        exact_energy(solver, targets, displacement + k * step * direction) for k in (-1, 0, 1)
    ]
    slope = (energies[2] - energies[0]) / (2 * step)
    curvature = (energies[2] - 2 * energies[1] + energies[0]) / step**2
    expected_slope = 4 * np.sum(gradient * direction)
    expected_curvature = 4 * np.sum(direction * finished(solver.hessian.apply_pieces(direction)))
    assert abs(slope - expected_slope) <= 1e-4 * abs(expected_slope)
    assert abs(curvature - expected_curvature) <= 1e-4 * abs(expected_curvature)


def in_one_piece(function):
    """`function` as a generator of pieces (pieces.py) with a single piece."""

    def pieces(vector):
        yield "all"
        return function(vector)

    return pieces


identity = in_one_piece(lambda vector: vector)


def test_steihaug_cg_solves_inside_the_region_and_stops_on_its_boundary():
    rng = np.random.default_rng(2)
    basis = np.linalg.qr(rng.standard_normal((12, 12)))[0]
    curvature = basis @ np.diag(np.linspace(0.1, 10, 12)) @ basis.T
    gradient = rng.standard_normal((4, 3))

    def apply(vector):
        return (curvature @ vector.ravel()).reshape(4, 3)

    solution = -np.linalg.solve(curvature, gradient.ravel()).reshape(4, 3)
    step, predicted, interior, _, length = finished(
        steihaug_cg_pieces(in_one_piece(apply), identity, gradient, 1e6, 1e-12, 50)
    )
    assert interior and np.allclose(step, solution, atol=1e-9)
    assert np.isclose(predicted, np.vdot(gradient, step) + 0.5 * np.vdot(step, apply(step)))
    assert np.isclose(length, np.linalg.norm(step))
    radius = 0.5 * np.linalg.norm(solution)
    step, predicted, interior, _, length = finished(
        steihaug_cg_pieces(in_one_piece(apply), identity, gradient, radius, 1e-12, 50)
    )
    assert not interior and np.isclose(np.linalg.norm(step), radius) and predicted < 0
    # Negative curvature: the step runs to the boundary along a descent direction.
    indefinite = curvature - 5.0 * np.eye(12)
    step, predicted, interior, _, _ = finished(steihaug_cg_pieces(
        in_one_piece(lambda vector: (indefinite @ vector.ravel()).reshape(4, 3)),
        identity, gradient, 1.0, 1e-12, 50,
    ))  # fmt: skip
    assert not interior and np.isclose(np.linalg.norm(step), 1.0)
    assert np.vdot(gradient, step) < 0 and predicted < 0


class PseudoHuber:
    """E(x) = 4 Σ (√(1 + x²) − 1) over the entries of a (u, 3) x, in ``converging``'s
    convention (g and H a quarter of E's gradient and Hessian): convex, nearly
    linear far from 0, so that a Newton step from there overshoots it by far."""

    def at_pieces(self, positions, rotations):
        self.curvature = (1.0 + positions**2) ** -1.5
        yield "all"

    def apply_pieces(self, direction):
        yield "all"
        return self.curvature * direction

    @staticmethod
    def gradient_at(displacement, rotations):
        yield "all"
        return displacement / np.sqrt(1.0 + displacement**2)

    @staticmethod
    def energy_at(displacement, rotations):
        yield "all"
        return rotations, 4.0 * float(np.sum(np.sqrt(1.0 + displacement**2) - 1.0))


def newton_on_pseudo_huber():
    start = np.linspace(2.0, 40.0, 12).reshape(4, 3)
    energy = finished(PseudoHuber.energy_at(start, None))[1]
    function = PseudoHuber()
    return finished(converging(
        function, lambda vector: vector, function.gradient_at, function.energy_at, start, None,
        energy, lambda displacement: displacement, 1.0, 1e-10, 200,
    ))  # fmt: skip


def test_a_rejected_step_is_backtracked_along_instead_of_lost(monkeypatch):
    result = newton_on_pseudo_huber()
    assert result.converged and np.abs(result.displacement).max() <= 1e-9
    assert result.backtracks >= 1
    assert np.all(np.diff(result.history) < 0)
    # Shrinking the radius alone, the same overshoots cost whole iterations, each a
    # linearization and a CG run, where a backtrack costs an energy.
    monkeypatch.setattr(arap_newton, "_BACKTRACKS", 0)
    shrinking = newton_on_pseudo_huber()
    assert shrinking.converged and shrinking.backtracks == 0
    assert result.iterations < shrinking.iterations
    assert result.cg_iterations < shrinking.cg_iterations
