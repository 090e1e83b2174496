"""Refining an interactive ARAP shape in slices (core/refinement.py)."""

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer
from tests.meshes import diagonal, twisted_targets

TOLERANCE = 1e-5


def bound(small_tube, **options):
    """An arap deformer whose cold interactive shape (from rest) is far from converged."""
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(
        vertices,
        faces,
        anchors,
        handles,
        method="arap",
        tolerance=TOLERANCE,
        initial_guess="rest",
        **options,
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
    # Two converged solves from different starts: each within a few steps of the
    # tolerance of the minimum (their quadratic last steps land closer).
    assert np.abs(refined - cold).max() <= 10 * TOLERANCE * scale
    np.testing.assert_array_equal(refined[small_tube[3]], targets)  # hard handles exact
    np.testing.assert_array_equal(refined[small_tube[2]], small_tube[0][small_tube[2]])


def test_the_refined_energy_is_the_converged_one_and_becomes_the_warm_start(small_tube):
    deformer, targets = bound(small_tube)
    deformer.deform(targets, interactive=True)
    interactive_energy = deformer.stats.energy
    run_to_the_end(deformer.refinement())
    refined_energy = deformer.stats.energy
    history = np.array(deformer.stats.energy_history)
    assert history[0] == pytest.approx(interactive_energy)
    assert (np.diff(history) <= 0).all() and refined_energy < interactive_energy
    deformer.deform(targets, warm_start=False)
    assert refined_energy == pytest.approx(deformer.stats.energy, rel=1e-6)
    # Warm from the refined shape, a converged deform has (almost) nothing left to do.
    deformer.deform(targets, interactive=True)
    run_to_the_end(deformer.refinement())
    deformer.deform(targets)
    assert deformer.stats.iterations <= 2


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
    # The new interactive result stands and is refined in turn, from itself.
    moved_on_energy = deformer.stats.energy
    refined = run_to_the_end(deformer.refinement())
    assert deformer.stats.energy_history[0] == pytest.approx(moved_on_energy)
    cold = deformer.deform(targets * 1.1, warm_start=False)
    assert np.abs(refined - cold).max() <= 10 * TOLERANCE * diagonal(small_tube[0])
    assert np.abs(moved_on - cold).max() > np.abs(refined - cold).max()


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


def test_a_slice_exceeds_its_budget_by_at_most_one_piece(small_tube, monkeypatch):
    deformer, targets = bound(small_tube)
    deformer.deform(targets, interactive=True)
    refinement = deformer.refinement()
    clock = FakeClock()
    # Pieces of irregular cost, up to `longest`, on the fake clock.
    rng = np.random.default_rng(7)
    longest = 0.02
    step = refinement.step

    def timed_step():
        clock.now += rng.uniform(0.1, 1.0) * longest
        return step()

    monkeypatch.setattr(refinement, "step", timed_step)
    budget = 1.0 / 30.0
    slices = []
    while True:
        start, pieces = clock.now, refinement.pieces
        finished = refinement.run(budget, clock)
        slices.append((clock.now - start, refinement.pieces - pieces))
        if finished:
            break
    assert len(slices) > 2
    assert all(length <= budget + longest for length, _ in slices)
    assert all(pieces >= 1 for _, pieces in slices)  # every slice progresses
    # A slice ends once its budget is spent: every one but the last reached it.
    assert all(length >= budget for length, _ in slices[:-1])
    cold = deformer.deform(targets, warm_start=False)
    assert np.abs(refinement.positions - cold).max() <= 10 * TOLERANCE * diagonal(small_tube[0])
