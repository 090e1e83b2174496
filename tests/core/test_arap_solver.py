"""ARAP (methods/arap.py): convergence, warm starts, libigl agreement, obtuse meshes."""

import igl
import numpy as np
import pytest

from laplace_addon.core import (
    LaplacianDeformer,
    arap_energy,
)
from laplace_addon.core.methods import arap as arap_method
from tests.meshes import (
    diagonal,
    grid,
    icosphere,
    read_botsch_case,
    read_shared_mesh,
    rotation,
    tube,
    twisted_targets,
)


def test_arap_converges_to_a_rigid_rotation_of_every_constraint():
    vertices, faces = icosphere(2)
    constrained = np.flatnonzero(np.abs(vertices[:, 2]) > 0.8)
    turn = rotation([1, 2, 0.5], 70)
    expected = vertices @ turn.T
    deformer = LaplacianDeformer(
        vertices, faces, [], constrained, method="arap", max_iterations=500, tolerance=1e-14
    )
    moved = deformer.deform(expected[constrained])
    assert abs(moved - expected).max() <= 1e-6 * diagonal(vertices)


def interactive_iterations(monkeypatch, iterations):
    """Make ``deform(interactive=True)`` run `iterations` L-BFGS iterations."""
    monkeypatch.setattr(arap_method, "INTERACTIVE_ITERATIONS", iterations)


@pytest.mark.parametrize("lbfgs_memory", [0, 5])
@pytest.mark.parametrize("initial_guess", ["rest", "harmonic"])
def test_arap_interactive_energy_never_increases(
    small_tube, initial_guess, lbfgs_memory, monkeypatch
):
    vertices, faces, anchors, handles = small_tube
    interactive_iterations(monkeypatch, 40)
    deformer = LaplacianDeformer(
        vertices,
        faces,
        anchors,
        handles,
        method="arap",
        initial_guess=initial_guess,
        lbfgs_memory=lbfgs_memory,
    )
    deformer.deform(twisted_targets(vertices, handles, degrees=120), interactive=True)
    assert deformer.stats.result == "interactive" and not deformer.stats.converged
    history = np.array(deformer.stats.energy_history)
    assert (np.diff(history) <= 1e-12 * history[0]).all()
    assert history[-1] < history[0]
    # It stops early only where no descent is left but rounding.
    assert len(history) == 41 or history[-2] - history[-1] <= 1e-8 * history[0]


@pytest.mark.parametrize("initial_guess", ["rest", "harmonic"])
def test_arap_converged_energy_never_increases(small_tube, initial_guess):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="arap", initial_guess=initial_guess
    )
    deformer.deform(twisted_targets(vertices, handles, degrees=120))
    stats = deformer.stats
    assert stats.result == "converged" and stats.converged
    assert stats.cg_iterations >= stats.iterations >= 1
    history = np.array(stats.energy_history)
    assert len(history) >= 2 and (np.diff(history) <= 1e-12 * history[0]).all()
    assert stats.energy < history[0]


def test_harmonic_initial_guess_starts_near_the_arap_minimum(small_tube):
    vertices, faces, anchors, handles = small_tube
    targets = twisted_targets(vertices, handles, degrees=120)
    first_energy = {}
    for guess in ("rest", "harmonic"):
        deformer = LaplacianDeformer(
            vertices, faces, anchors, handles, method="arap", max_iterations=1, initial_guess=guess
        )
        deformer.deform(targets)
        first_energy[guess] = deformer.stats.energy_history[0]
    assert first_energy["harmonic"] < 0.2 * first_energy["rest"]


def test_arap_stops_on_the_largest_vertex_step_and_the_cap_reports_capped(small_tube):
    vertices, faces, anchors, handles = small_tube
    targets = twisted_targets(vertices, handles, degrees=90)
    coarse = LaplacianDeformer(vertices, faces, anchors, handles, method="arap", tolerance=1e-2)
    loose = coarse.deform(targets)
    fine = LaplacianDeformer(vertices, faces, anchors, handles, method="arap", tolerance=1e-8)
    tight = fine.deform(targets)
    assert coarse.stats.converged and fine.stats.converged
    assert coarse.stats.last_step <= 1e-2 and fine.stats.last_step <= 1e-8
    assert 1 <= coarse.stats.iterations < fine.stats.iterations
    assert abs(loose - tight).max() > 1e-6 * diagonal(vertices)
    # A warm start at the minimum stays there: its first step is under the tolerance.
    again = fine.deform(targets)
    assert fine.stats.iterations <= 2
    assert abs(again - tight).max() <= 1e-7 * diagonal(vertices)
    capped = LaplacianDeformer(
        vertices, faces, anchors, handles, method="arap", tolerance=1e-8, max_iterations=2
    )
    capped.deform(targets)
    assert capped.stats.result == "capped" and not capped.stats.converged
    assert capped.stats.iterations == 2


def test_arap_converged_default_matches_a_long_reference(monkeypatch):
    # A 90° bend of a tube of ~3000 vertices: the reference is 1000 L-BFGS iterations.
    vertices, faces, index = tube(rings=100, segments=30, height=10.0)
    anchors, handles = index[0], index[-1]
    top = vertices[handles].mean(axis=0)
    turn = rotation([0, 1, 0], 90)
    arc_end = np.array([20.0 / np.pi, 0.0, 20.0 / np.pi])
    targets = (vertices[handles] - top) @ turn.T + arc_end
    converged = LaplacianDeformer(vertices, faces, anchors, handles).deform(targets)
    interactive_iterations(monkeypatch, 1000)
    reference = LaplacianDeformer(vertices, faces, anchors, handles)
    expected = reference.deform(targets, interactive=True)
    error = np.linalg.norm(converged - expected, axis=1).max()
    assert error <= 1e-3 * diagonal(vertices)
    # and the budget a drag gets today is far from it: the test can fail.
    interactive_iterations(monkeypatch, 10)
    dragged = reference.deform(targets, warm_start=False, interactive=True)
    assert np.linalg.norm(dragged - expected, axis=1).max() > 10 * error


@pytest.mark.slow
def test_arap_stopping_rule_verifies_a_short_step_before_it_stops():
    # The Botsch–Sorkine plane, its handle raised: a step solved only to the
    # inner solves' forcing term is short here while a slow mode is still
    # untouched, and the default rule (1e-4) on such steps stopped after 11
    # Newton iterations 0.74% of the diagonal from the minimum. Verified, it
    # lands within 4e-6. The reference runs Newton to a step of 1e-8 (within
    # 1e-11 of one run to rounding); the target is 0.1% of the diagonal.
    vertices, faces, labels, matrix = read_botsch_case("plane")
    anchors, handles = np.flatnonzero(labels == 0), np.flatnonzero(labels == 2)
    targets = vertices[handles] @ matrix[:3, :3].T + matrix[:3, 3]

    def converged(**options):
        deformer = LaplacianDeformer(vertices, faces, anchors, handles, **options)
        return deformer.deform(targets, warm_start=False), deformer.stats

    reference, reference_stats = converged(tolerance=1e-8)
    assert reference_stats.converged
    default, stats = converged()
    assert stats.converged and stats.result == "converged"
    size = diagonal(vertices)
    assert np.linalg.norm(default - reference, axis=1).max() <= 1e-4 * size
    assert stats.iterations > 11  # where the unverified rule stopped


def test_arap_without_warm_start_is_reproducible(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method="arap")
    targets = twisted_targets(vertices, handles, degrees=90)
    first = deformer.deform(targets, warm_start=False)
    deformer.deform(twisted_targets(vertices, handles, degrees=10))
    again = deformer.deform(targets, warm_start=False)
    np.testing.assert_array_equal(first, again)


def libigl_arap(vertices, faces, fixed, fixed_positions, iterations):
    data = igl.ARAPData()
    data.energy = igl.ARAP_ENERGY_TYPE_SPOKES
    data.max_iter = iterations
    igl.arap_precomputation(vertices, faces, 3, fixed.astype(np.int32), data)
    guess = vertices.copy()
    guess[fixed] = fixed_positions
    return igl.arap_solve(fixed_positions, data, guess)


@pytest.mark.parametrize("name", ["bar", "cactus", "cylinder"])
def test_arap_agrees_with_libigl_on_the_botsch_sorkine_cases(name, monkeypatch):
    # libigl's local step is an exact SVD; with exact local steps the iterates match.
    monkeypatch.setattr(arap_energy, "_LOCAL_STEP_TOLERANCE", 1e-5)
    interactive_iterations(monkeypatch, 10)
    vertices, faces, labels, matrix = read_botsch_case(name)
    anchors, handles = np.flatnonzero(labels == 0), np.flatnonzero(labels == 2)
    targets = vertices[handles] @ matrix[:3, :3].T + matrix[:3, 3]
    iterations = 10
    theirs = libigl_arap(
        vertices,
        faces,
        np.concatenate([anchors, handles]),
        np.vstack([vertices[anchors], targets]),
        iterations,
    )
    # libigl's plain iteration: from the rest shape, no acceleration.
    deformer = LaplacianDeformer(
        vertices,
        faces,
        anchors,
        handles,
        method="arap",
        initial_guess="rest",
        lbfgs_memory=0,
        keep_negative_weights=True,
    )
    ours = deformer.deform(targets, warm_start=False, interactive=True)
    assert deformer.stats.iterations == iterations
    assert abs(ours - theirs).max() <= 1e-3 * diagonal(vertices)


def test_one_newton_step_local_steps_converge_to_the_exact_local_steps_fixed_point(monkeypatch):
    vertices, faces, labels, matrix = read_botsch_case("cactus")
    anchors, handles = np.flatnonzero(labels == 0), np.flatnonzero(labels == 2)
    targets = vertices[handles] @ matrix[:3, :3].T + matrix[:3, 3]
    interactive_iterations(monkeypatch, 300)

    def converged():
        return LaplacianDeformer(vertices, faces, anchors, handles, method="arap").deform(
            targets, warm_start=False, interactive=True
        )

    one_step = converged()
    monkeypatch.setattr(arap_energy, "_LOCAL_STEP_TOLERANCE", 1e-5)
    assert abs(one_step - converged()).max() <= 1e-5 * diagonal(vertices)


@pytest.mark.parametrize("name", ["bar", "cactus"])
def test_arap_error_after_k_iterations_is_no_worse_than_libigls(name, monkeypatch):
    vertices, faces, labels, _ = read_botsch_case(name)
    constrained = np.flatnonzero(labels != 1)
    center = vertices.mean(axis=0)
    expected = (vertices - center) @ rotation([1, 0, 0], 40).T + center
    for iterations in (1, 5, 20):
        theirs = libigl_arap(vertices, faces, constrained, expected[constrained], iterations)
        interactive_iterations(monkeypatch, iterations)
        ours = LaplacianDeformer(
            vertices, faces, [], constrained, method="arap", keep_negative_weights=True
        ).deform(expected[constrained], warm_start=False, interactive=True)
        their_error = abs(theirs - expected).max()
        our_error = abs(ours - expected).max()
        assert our_error <= their_error * 1.001 + 1e-9 * diagonal(vertices)


def test_arap_twists_a_tube_half_a_turn_in_one_deform():
    vertices, faces, index = tube(rings=60, segments=16, height=10.0)
    handles = index[-1]
    targets = twisted_targets(vertices, handles, degrees=180, shift=(0.0, 0.0, 0.0))
    deformer = LaplacianDeformer(vertices, faces, index[0], handles, method="arap")
    moved = deformer.deform(targets)
    middle = index[30, 0]
    turned = np.degrees(
        np.arctan2(moved[middle, 1], moved[middle, 0])
        - np.arctan2(vertices[middle, 1], vertices[middle, 0])
    )
    assert 80 < turned % 360 < 100, "the twist spreads along the tube, half way at mid-height"


@pytest.mark.parametrize("name", ["libigl_bunny.off", "libigl_decimated-knight.off"])
def test_arap_keeps_real_meshes_with_obtuse_triangles_at_rest(name):
    # These meshes have cells whose rest covariance is indefinite with the raw
    # cotangent weights; without rest-stable weights ARAP drifts from rest.
    vertices, faces = read_shared_mesh(name)
    anchors, handles = obtuse_mesh_constraints(vertices)
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="arap", keep_negative_weights=True
    )
    assert deformer.stats.clamped_weights > 0
    lifted = deformer.deform(vertices[handles] + [0.0, 0.05 * diagonal(vertices), 0.0])
    assert abs(lifted - vertices).max() > 0.01 * diagonal(vertices)
    # A tiny motion barely moves the mesh: rest is a fixed point of the iteration.
    nudged = deformer.deform(vertices[handles] + 1e-9 * diagonal(vertices), warm_start=False)
    assert abs(nudged - vertices).max() <= 1e-7 * diagonal(vertices)
    # Handles back at rest after a drag: exactly the rest shape, warm start or not.
    np.testing.assert_array_equal(deformer.deform(vertices[handles]), vertices)


def obtuse_mesh_constraints(vertices):
    height = vertices[:, 1]
    low, high = np.quantile(height, [0.1, 0.9])
    return np.flatnonzero(height < low), np.flatnonzero(height > high)


@pytest.mark.parametrize("name", ["libigl_bunny.off", "libigl_camelhead.off"])
def test_arap_does_not_slide_away_from_rest_on_meshes_with_obtuse_triangles(name):
    # With negative weights the rest shape is a saddle of the ARAP energy: a small
    # move of the handles let the bunny slide 3.6x and the camel head 14x as far.
    vertices, faces = read_shared_mesh(name)
    anchors, handles = obtuse_mesh_constraints(vertices)
    move = 1e-3 * diagonal(vertices)
    targets = vertices[handles] + [0.0, 0.0, move]
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method="arap")
    assert deformer.stats.clamped_weights == (deformer.edge_weights < 0).sum() > 0

    moved = deformer.deform(targets, warm_start=False)

    assert abs(moved - vertices).max() <= 1.05 * move
    assert deformer.stats.energy >= 0.0


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(
    "motion",
    [
        rotation([1, 0, 0], 180),
        rotation([0, 1, 0], 180),
        np.diag([-1.0, 1, 1]),
        np.diag([1.0, -1, 1]),
    ],
    ids=["half-turn-x", "half-turn-y", "mirror-x", "mirror-y"],
)
def test_arap_turns_or_mirrors_a_symmetric_planar_handle_exactly(motion):
    # tr B = 0 at the harmonic guess's identity start: "SVD did not converge".
    vertices, faces = grid(9, 9)
    index = np.arange(81).reshape(9, 9)
    handles = index[3:6, 6:].ravel()
    center = vertices[handles].mean(axis=0)
    targets = (vertices[handles] - center) @ motion.T + center
    deformer = LaplacianDeformer(vertices, faces, index[:, 0], handles, method="arap")
    moved = deformer.deform(targets)
    assert np.isfinite(moved).all() and np.isfinite(deformer.stats.energy)
    assert deformer.stats.max_residual <= 1e-12
    assert deformer.stats.energy_history[-1] <= deformer.stats.energy_history[0]


def test_forget_warm_start_makes_the_next_deform_cold(small_tube):
    vertices, faces, anchors, handles = small_tube
    targets = twisted_targets(vertices, handles, degrees=90)
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method="arap")
    deformer.deform(twisted_targets(vertices, handles, degrees=40), interactive=True)
    warm = deformer.deform(targets, interactive=True)
    deformer.forget_warm_start()
    forgotten = deformer.deform(targets, interactive=True)
    cold = LaplacianDeformer(vertices, faces, anchors, handles, method="arap").deform(
        targets, warm_start=False, interactive=True
    )
    np.testing.assert_array_equal(forgotten, cold)
    assert np.abs(warm - cold).max() > 1e-6 * diagonal(vertices)


def test_forget_warm_start_leaves_the_rest_shape_exact_and_nothing_to_refine(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method="arap")
    deformer.deform(twisted_targets(vertices, handles, degrees=40), interactive=True)
    stale = deformer.refinement()
    assert deformer.stats.result == "interactive"
    deformer.forget_warm_start()
    assert deformer.stats.result == "converged" and deformer.stats.converged
    assert deformer.stats.energy == 0.0 and deformer.stats.iterations == 0
    with pytest.raises(ValueError, match="nothing to refine"):
        deformer.refinement()
    assert stale.stale  # an earlier refinement may not write over the rest shape
    with pytest.raises(ValueError, match="stale"):
        stale.step()
