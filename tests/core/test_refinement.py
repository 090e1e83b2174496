"""Refining an interactive ARAP shape in slices (core/refinement.py)."""

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, arap_newton, lbfgs, rotations
from laplace_addon.core import refinement as core_refinement
from laplace_addon.core.arap_energy import ArapTerms
from laplace_addon.core.methods import arap as arap_method
from tests.meshes import diagonal, twisted_targets

TOLERANCE = 1e-5


def bound(small_tube, **options):
    """An arap deformer whose cold interactive shape (from rest, by default) is far from
    converged."""
    vertices, faces, anchors, handles = small_tube
    options.setdefault("initial_guess", "rest")
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="arap", tolerance=TOLERANCE, **options
    )
    return deformer, twisted_targets(vertices, handles, degrees=120)


def run_to_the_end(refinement):
    while not refinement.step():
        pass
    return refinement.positions


def test_refinement_reaches_the_cold_converged_shape(small_tube):
    deformer, targets = bound(small_tube)
    interactive = deformer.deform(targets, interactive=True)
    refinement = deformer.refinement()
    assert not refinement.done and refinement.positions is None

    refined = run_to_the_end(refinement)

    assert deformer.stats.result == "refined" and deformer.stats.converged
    assert refinement.pieces > 1  # it ran in pieces, not as one solve
    cold = deformer.deform(targets, warm_start=False)
    scale = diagonal(small_tube[0])
    # The interactive shape was far from converged; the refined one is not.
    assert np.abs(interactive - cold).max() > 100 * TOLERANCE * scale
    # The refinement solves cold, as a frame change or a render does: their shape.
    assert np.abs(refined - cold).max() <= 1e-12 * scale
    np.testing.assert_array_equal(refined[small_tube[3]], targets)  # hard handles exact
    np.testing.assert_array_equal(refined[small_tube[2]], small_tube[0][small_tube[2]])


def test_the_refined_energy_is_the_converged_one_and_becomes_the_warm_start(small_tube):
    deformer, targets = bound(small_tube)
    deformer.deform(targets, interactive=True)
    interactive_energy = deformer.stats.energy
    run_to_the_end(deformer.refinement())
    refined_energy = deformer.stats.energy
    history = np.array(deformer.stats.energy_history)
    assert (np.diff(history) <= 0).all() and refined_energy < interactive_energy
    # Cold, as a frame change solves: the same iterates to the same energy.
    deformer.deform(targets, warm_start=False)
    np.testing.assert_allclose(deformer.stats.energy_history, history, rtol=1e-12)
    assert refined_energy == pytest.approx(deformer.stats.energy, rel=1e-12)
    # Warm from the refined shape, a converged deform has (almost) nothing left to do:
    # a few Newton steps that barely move. (How many is decided at rounding level: its
    # first trust region is the local/global step's length, shorter than Newton's
    # along the slow modes, and whether it grows depends on energy differences of
    # 1e-16: one to three on the platforms tested.)
    deformer.deform(targets, interactive=True)
    refined = run_to_the_end(deformer.refinement())
    again = deformer.deform(targets)
    assert deformer.stats.result == "converged" and deformer.stats.iterations <= 3
    assert np.abs(again - refined).max() <= TOLERANCE * diagonal(small_tube[0])


def exact_energy(deformer, targets, positions):
    """The ARAP energy (the deformer's units) of `positions`, rotations to rounding."""
    solver = deformer._solver
    local_targets = (targets - deformer._origin) / deformer._unit
    unknown = deformer.unknown
    displacement = (positions[unknown] - deformer.rest[unknown]) / deformer._unit
    rotations, _ = solver._local_step(local_targets, displacement, None, 1e-12)
    return solver._local_step(local_targets, displacement, rotations, 1e-12)[1]


def test_previews_show_the_solve_settling_with_the_constraints_exact(small_tube):
    vertices, _, anchors, handles = small_tube
    deformer, targets = bound(small_tube)
    interactive = deformer.deform(targets, interactive=True)
    refinement = deformer.refinement()
    assert refinement.take_preview() is None  # nothing kept yet
    previews = []
    while not refinement.step():
        shape = refinement.take_preview()
        if shape is not None:
            previews.append(shape)
            assert refinement.take_preview() is None  # each is given once
    assert refinement.take_preview() is None  # finished: the result is in positions

    assert len(previews) >= 5
    energies = [exact_energy(deformer, targets, shape) for shape in previews]
    start = exact_energy(deformer, targets, interactive)
    assert energies[0] < start
    assert np.all(np.diff(energies) <= 1e-12 * start)  # settling, never climbing
    for shape in previews:
        np.testing.assert_array_equal(shape[handles], targets)
        np.testing.assert_array_equal(shape[anchors], vertices[anchors])
    # The result is the last iterate kept, no worse than any shown before it.
    assert exact_energy(deformer, targets, refinement.positions) <= energies[-1]


def test_a_stale_refinement_gives_no_preview(small_tube):
    deformer, targets = bound(small_tube)
    deformer.deform(targets, interactive=True)
    refinement = deformer.refinement()
    while refinement.pieces < 40:
        refinement.step()
    deformer.deform(targets * 1.1, interactive=True)
    assert refinement.stale and refinement.take_preview() is None


def test_a_deform_between_slices_makes_the_refinement_stale(small_tube):
    deformer, targets = bound(small_tube)
    deformer.deform(targets, interactive=True)
    refinement = deformer.refinement()
    for _ in range(3):
        assert not refinement.step()
    moved_on = deformer.deform(targets * 1.1, interactive=True)  # the handles moved again

    assert refinement.stale
    with pytest.raises(ValueError, match="stale"):
        refinement.step()
    assert refinement.positions is None  # its result is never produced
    assert deformer.stats.result == "interactive"
    # The new interactive result stands and is refined in turn, for its own targets.
    refined = run_to_the_end(deformer.refinement())
    cold = deformer.deform(targets * 1.1, warm_start=False)
    assert np.abs(refined - cold).max() <= 1e-12 * diagonal(small_tube[0])
    assert np.abs(moved_on - cold).max() > 0.0


def test_only_an_interactive_arap_result_can_be_refined(small_tube):
    deformer, targets = bound(small_tube)
    with pytest.raises(ValueError, match="nothing to refine"):
        deformer.refinement()
    deformer.deform(targets)  # converged already
    with pytest.raises(ValueError, match="nothing to refine"):
        deformer.refinement()
    deformer.deform(targets, interactive=True)
    run_to_the_end(deformer.refinement())
    with pytest.raises(ValueError, match="nothing to refine"):  # refined once is enough
        deformer.refinement()
    vertices, faces, anchors, handles = small_tube
    naive = LaplacianDeformer(vertices, faces, anchors, handles, method="naive")
    naive.deform(targets, interactive=True)
    with pytest.raises(ValueError, match="nothing to refine"):
        naive.refinement()


class FakeClock:
    """Seconds that only the test advances."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def sliced(refinement, clock, cost, budget, monkeypatch):
    """Run `refinement` in slices of `budget` on the fake `clock`, each piece costing
    `cost()` seconds of it: (seconds, pieces) of each slice."""
    step = refinement.step

    def timed_step():
        clock.now += cost()
        return step()

    monkeypatch.setattr(refinement, "step", timed_step)
    slices = []
    while True:
        start, pieces = clock.now, refinement.pieces
        finished = refinement.run(budget, clock)
        slices.append((clock.now - start, refinement.pieces - pieces))
        if finished:
            return slices


def test_a_slice_ends_before_a_piece_that_would_overrun_its_budget(small_tube, monkeypatch):
    deformer, targets = bound(small_tube)
    deformer.deform(targets, interactive=True)
    refinement = deformer.refinement()
    budget = 1.0 / 30.0
    slices = sliced(refinement, FakeClock(), lambda: 0.007, budget, monkeypatch)
    assert len(slices) > 2
    # Pieces of 7 ms: four fit in 33 ms, a fifth would end at 35 ms (38.5 as budgeted).
    assert all(length <= budget for length, _ in slices)
    assert all(pieces == 4 for _, pieces in slices[:-1])
    cold = deformer.deform(targets, warm_start=False)
    assert np.abs(refinement.positions - cold).max() <= 10 * TOLERANCE * diagonal(small_tube[0])


def test_a_slice_exceeds_its_budget_by_at_most_one_piece(small_tube, monkeypatch):
    deformer, targets = bound(small_tube)
    deformer.deform(targets, interactive=True)
    refinement = deformer.refinement()
    # Pieces of irregular cost, up to `longest`, on the fake clock.
    rng = np.random.default_rng(7)
    longest = 0.02
    budget = 1.0 / 30.0
    slices = sliced(
        refinement, FakeClock(), lambda: rng.uniform(0.1, 1.0) * longest, budget, monkeypatch
    )
    assert len(slices) > 2
    assert all(length <= budget + longest for length, _ in slices)
    assert all(pieces >= 1 for _, pieces in slices)  # every slice progresses
    # A slice ends only when another piece as long as a recent one, with the
    # margin, might not fit.
    margin = core_refinement.EXPECTED_MARGIN
    assert all(length > budget - margin * longest for length, _ in slices[:-1])
    cold = deformer.deform(targets, warm_start=False)
    assert np.abs(refinement.positions - cold).max() <= 10 * TOLERANCE * diagonal(small_tube[0])


@pytest.mark.parametrize("initial_guess", ["rest", "harmonic"])
def test_every_piece_is_bounded_and_the_pieces_change_no_iterate(
    small_tube, monkeypatch, initial_guess
):
    # Blocks far smaller than the mesh, so that its 160 cells make several of them.
    cells, pairs = 16, 1
    monkeypatch.setattr(rotations, "_BLOCK", cells)
    monkeypatch.setattr(arap_newton, "_CELLS", cells)
    monkeypatch.setattr(lbfgs, "PAIRS_PER_PIECE", pairs)
    deformer, targets = bound(small_tube, initial_guess=initial_guess)
    unsliced = bound(small_tube, initial_guess=initial_guess)[0]
    for each in (deformer, unsliced):
        each.deform(targets, interactive=True)
    converged = unsliced.deform(targets, warm_start=False)  # the same solve, cold, at once
    # Every part of the work whose cost grows with the mesh, logged as it runs.
    work = []

    def logged(kind, function, width=None):
        def run(*arguments):
            work.append((kind, None if width is None else width(*arguments)))
            return function(*arguments)

        return run

    def columns(*arguments):
        return arguments[1].shape[1]

    monkeypatch.setattr(
        rotations, "_refine_block", logged("cells", rotations._refine_block, columns)
    )
    for name in ("_inverse_rotation_hessians", "_rotation_changes"):
        monkeypatch.setattr(arap_newton, name, logged("cells", getattr(arap_newton, name), columns))
    # And every other pass over the whole mesh: a piece holds one at most.
    for name in ("covariances", "loads", "right_hand_side", "energy"):
        monkeypatch.setattr(ArapTerms, name, logged("sparse", getattr(ArapTerms, name)))
    monkeypatch.setattr(
        arap_method, "rotation_from_vector", logged("sparse", arap_method.rotation_from_vector)
    )
    for module in (arap_newton, lbfgs):
        monkeypatch.setattr(module, "inner", logged("inner", module.inner))
    factorization = deformer._solver.system.factorization
    monkeypatch.setattr(factorization, "solve", logged("sparse", factorization.solve))

    refinement = deformer.refinement()
    names = []
    while not refinement.step():
        names.append(refinement.last_piece)
        kinds = [kind for kind, _ in work]
        # One sparse product (covariances, loads, a back-substitution) or one block
        # of cells at most, and a piece's pairs' inner products (three per pair an
        # update takes in) besides a CG step's own (six at most: its curvature, the
        # region test, the step to the boundary and the model's value).
        assert kinds.count("sparse") + kinds.count("cells") <= 1, (names[-1], work)
        assert all(width <= cells for kind, width in work if kind == "cells")
        assert kinds.count("inner") <= 3 * pairs + 6, (names[-1], kinds.count("inner"))
        work.clear()

    cell_count = deformer._solver.terms.active.size
    assert cell_count > 6 * cells
    trial = names.index("trial step: covariances")
    blocks = names[trial + 1 :].index("trial step: energy")
    assert blocks == -(-cell_count // cells)  # the local step split over its blocks
    assert "hessian product: cells" in names
    # A preconditioner's loop over its curvature pairs split over pieces.
    assert any(
        names[index : index + 2] == ["preconditioner: pairs"] * 2 for index in range(len(names))
    )
    # Bit for bit the converged deform's result: the pieces change no arithmetic.
    np.testing.assert_array_equal(refinement.positions, converged)
    assert deformer.stats.iterations == unsliced.stats.iterations
