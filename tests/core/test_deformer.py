"""LaplacianDeformer: invariants, exact constraints, libigl agreement, the report's limitation."""

import igl
import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, arap, cotangent_laplacian, row_normalized
from tests.meshes import (
    diagonal,
    grid,
    icosphere,
    read_botsch_case,
    read_shared_mesh,
    rotation,
    tube,
)

METHODS = ["naive", "lse", "arap"]
CONSTRAINTS = ["hard", "soft"]


@pytest.fixture(scope="module")
def small_tube():
    vertices, faces, index = tube(rings=16, segments=10, height=5.0)
    return vertices, faces, index[0], index[-1]


def twisted_targets(vertices, handles, degrees=45.0, shift=(0.3, 0.0, 0.5)):
    center = vertices[handles].mean(axis=0)
    return (vertices[handles] - center) @ rotation([0, 0, 1], degrees).T + center + shift


@pytest.mark.parametrize("constraints", CONSTRAINTS)
@pytest.mark.parametrize("method", METHODS)
def test_unmoved_handles_give_the_rest_shape(small_tube, method, constraints):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method=method, constraints=constraints
    )
    assert abs(deformer.deform(vertices[handles]) - vertices).max() <= 1e-10


@pytest.mark.parametrize("method", METHODS)
def test_hard_constraints_are_met_exactly(small_tube, method):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method=method)
    targets = twisted_targets(vertices, handles)
    moved = deformer.deform(targets)
    tolerance = 1e-9 * diagonal(vertices)
    assert abs(moved[handles] - targets).max() <= tolerance
    assert abs(moved[anchors] - vertices[anchors]).max() <= tolerance
    assert deformer.stats.max_residual <= tolerance
    free = np.setdiff1d(np.arange(len(vertices)), np.concatenate([anchors, handles]))
    assert abs(moved[free] - vertices[free]).max() > 0.1, "the free region follows the handle"


@pytest.mark.parametrize("weights", ["cotangent", "uniform"])
@pytest.mark.parametrize("constraints", CONSTRAINTS)
@pytest.mark.parametrize("method", METHODS)
def test_translating_every_constraint_translates_the_mesh(small_tube, method, constraints, weights):
    vertices, faces, anchors, handles = small_tube
    constrained = np.concatenate([anchors, handles])
    shift = np.array([0.7, -1.2, 2.5])
    deformer = LaplacianDeformer(
        vertices, faces, [], constrained, method=method, constraints=constraints, weights=weights
    )
    moved = deformer.deform(vertices[constrained] + shift)
    assert abs(moved - (vertices + shift)).max() <= 1e-9 * diagonal(vertices)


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


@pytest.mark.parametrize("lbfgs_memory", [0, 5])
@pytest.mark.parametrize("initial_guess", ["rest", "harmonic"])
def test_arap_energy_never_increases(small_tube, initial_guess, lbfgs_memory):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(
        vertices,
        faces,
        anchors,
        handles,
        method="arap",
        max_iterations=40,
        tolerance=0,
        initial_guess=initial_guess,
        lbfgs_memory=lbfgs_memory,
    )
    deformer.deform(twisted_targets(vertices, handles, degrees=120))
    history = np.array(deformer.stats.energy_history)
    assert (np.diff(history) <= 1e-12 * history[0]).all()
    assert history[-1] < history[0]
    # With tolerance 0 it stops early only where no descent is left but rounding.
    assert len(history) == 41 or history[-2] - history[-1] <= 1e-8 * history[0]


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


def test_arap_tolerance_stops_early_and_warm_start_keeps_converging(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="arap", max_iterations=200, tolerance=1e-3
    )
    targets = twisted_targets(vertices, handles, degrees=90)
    deformer.deform(targets)
    first = deformer.stats
    assert 1 <= first.iterations < 200
    energy_after_first = first.energy
    deformer.deform(targets)
    assert deformer.stats.energy <= energy_after_first


def test_arap_without_warm_start_is_reproducible(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method="arap")
    targets = twisted_targets(vertices, handles, degrees=90)
    first = deformer.deform(targets, warm_start=False)
    deformer.deform(twisted_targets(vertices, handles, degrees=10))
    again = deformer.deform(targets, warm_start=False)
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("method", METHODS)
def test_ten_handle_targets_cost_no_factorization_beyond_bind(small_tube, method):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method=method)
    # LSE's scale correction factors the naive system too: two per bind, never per deform.
    expected = 2 if method == "lse" else 1
    assert deformer.stats.factorizations == expected
    for degrees in np.linspace(0, 90, 10):
        deformer.deform(twisted_targets(vertices, handles, degrees=degrees))
    assert deformer.stats.factorizations == expected
    assert deformer.stats.deform_calls == 10


def test_lse_without_scale_correction_is_one_factorization(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="lse", scale_correction=False
    )
    for degrees in np.linspace(0, 90, 10):
        deformer.deform(twisted_targets(vertices, handles, degrees=degrees))
    assert deformer.stats.factorizations == 1


def test_soft_constraints_solve_the_reports_augmented_system():
    vertices, faces = grid(7, 7, bump=0.2)
    anchors = np.arange(7)
    handles = np.arange(42, 49)
    weight = 3.0
    targets = vertices[handles] + [0.0, 0.2, 0.4]
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="naive", constraints="soft", soft_weight=weight
    )
    moved = deformer.deform(targets)
    # L̃ = [L̄; w I_C] and the right-hand side (Δ | w U′), solved by dense least squares.
    normalized = row_normalized(cotangent_laplacian(vertices, faces)).toarray()
    constrained = np.concatenate([anchors, handles])
    selector = np.zeros((len(constrained), len(vertices)))
    selector[np.arange(len(constrained)), constrained] = weight
    augmented = np.vstack([normalized, selector])
    rhs = np.vstack([normalized @ vertices, weight * np.vstack([vertices[anchors], targets])])
    expected = np.linalg.lstsq(augmented, rhs, rcond=None)[0]
    assert abs(moved - expected).max() <= 1e-9
    assert deformer.stats.max_residual > 1e-6, "soft constraints are approximate"


@pytest.mark.parametrize("method", METHODS)
def test_soft_constraints_approach_hard_ones_as_the_weight_grows(small_tube, method):
    vertices, faces, anchors, handles = small_tube
    targets = twisted_targets(vertices, handles)
    hard = LaplacianDeformer(vertices, faces, anchors, handles, method=method).deform(targets)
    residuals = []
    for weight in (1.0, 100.0):
        soft = LaplacianDeformer(
            vertices, faces, anchors, handles, method=method, constraints="soft", soft_weight=weight
        )
        moved = soft.deform(targets)
        residuals.append(soft.stats.max_residual)
    assert residuals[1] < 0.1 * residuals[0]
    assert abs(moved - hard).max() < 0.05 * diagonal(vertices)


@pytest.mark.parametrize("method", METHODS)
def test_vertices_outside_the_roi_stay_at_rest_and_leave_the_system(method):
    vertices, faces, index = tube(rings=40, segments=12, height=10.0)
    roi = index[20:].ravel()
    anchors = index[20]
    handles = index[-1]
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method=method, roi=roi)
    moved = deformer.deform(twisted_targets(vertices, handles))
    outside = index[:20].ravel()
    np.testing.assert_array_equal(moved[outside], vertices[outside])
    assert deformer.stats.unknowns == len(roi) - len(anchors) - len(handles)
    assert abs(moved[index[30]] - vertices[index[30]]).max() > 0.01


def test_botsch_sorkine_roi_from_sel_labels_matches_anchoring_the_outside():
    vertices, faces, labels, matrix = read_botsch_case("cylinder")
    handles = np.flatnonzero(labels == 2)
    targets = vertices[handles] @ matrix[:3, :3].T + matrix[:3, 3]
    by_roi = LaplacianDeformer(
        vertices, faces, [], handles, method="naive", roi=np.flatnonzero(labels != 0)
    ).deform(targets)
    by_anchors = LaplacianDeformer(
        vertices, faces, np.flatnonzero(labels == 0), handles, method="naive"
    ).deform(targets)
    assert abs(by_roi - by_anchors).max() <= 1e-9 * diagonal(vertices)


def rigid_rotation_errors(name, degrees, methods):
    vertices, faces, labels, _ = read_botsch_case(name)
    constrained = np.flatnonzero(labels != 1)
    center = vertices.mean(axis=0)
    expected = (vertices - center) @ rotation([1, 0, 0], degrees).T + center
    errors = {}
    for label, options in methods.items():
        deformer = LaplacianDeformer(vertices, faces, [], constrained, **options)
        moved = deformer.deform(expected[constrained])
        errors[label] = abs(moved - expected).max() / diagonal(vertices)
    return errors


@pytest.mark.parametrize("degrees", [10, 20, 30])
def test_lse_is_far_closer_than_naive_under_moderate_rotation_of_the_bar(degrees):
    errors = rigid_rotation_errors(
        "bar", degrees, {"naive": {"method": "naive"}, "lse": {"method": "lse"}}
    )
    # The report's limitation: δ keeps its rest orientation, so the rotated bar is
    # distorted by over 1% of its size already at 10°, growing with the angle.
    assert errors["naive"] > 1e-3 * degrees
    assert errors["lse"] < errors["naive"] / 5


@pytest.mark.parametrize("degrees", [20, 25])
def test_scale_correction_stops_lse_shrinking_the_cactus_arms(degrees):
    errors = rigid_rotation_errors(
        "cactus",
        degrees,
        {
            "naive": {"method": "naive"},
            "linearized": {"method": "lse", "scale_correction": False},
            "corrected": {"method": "lse"},
        },
    )
    # Without the correction the linearized similarities shrink the arms until
    # LSE is no better than naive; with it LSE is better than both by far.
    assert errors["linearized"] > 0.95 * errors["naive"]
    assert errors["corrected"] < 0.6 * errors["naive"]
    assert errors["corrected"] < 0.6 * errors["linearized"]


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
    monkeypatch.setattr(arap, "_LOCAL_STEP_TOLERANCE", 1e-5)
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
        max_iterations=iterations,
        tolerance=0,
        initial_guess="rest",
        lbfgs_memory=0,
        keep_negative_weights=True,
    )
    ours = deformer.deform(targets, warm_start=False)
    assert deformer.stats.iterations == iterations
    assert abs(ours - theirs).max() <= 1e-3 * diagonal(vertices)


def test_one_newton_step_local_steps_converge_to_the_exact_local_steps_fixed_point(monkeypatch):
    vertices, faces, labels, matrix = read_botsch_case("cactus")
    anchors, handles = np.flatnonzero(labels == 0), np.flatnonzero(labels == 2)
    targets = vertices[handles] @ matrix[:3, :3].T + matrix[:3, 3]

    def converged():
        return LaplacianDeformer(
            vertices, faces, anchors, handles, method="arap", max_iterations=300, tolerance=0
        ).deform(targets, warm_start=False)

    one_step = converged()
    monkeypatch.setattr(arap, "_LOCAL_STEP_TOLERANCE", 1e-5)
    assert abs(one_step - converged()).max() <= 1e-5 * diagonal(vertices)


@pytest.mark.parametrize("name", ["bar", "cactus"])
def test_arap_error_after_k_iterations_is_no_worse_than_libigls(name):
    vertices, faces, labels, _ = read_botsch_case(name)
    constrained = np.flatnonzero(labels != 1)
    center = vertices.mean(axis=0)
    expected = (vertices - center) @ rotation([1, 0, 0], 40).T + center
    for iterations in (1, 5, 20):
        theirs = libigl_arap(vertices, faces, constrained, expected[constrained], iterations)
        ours = LaplacianDeformer(
            vertices,
            faces,
            [],
            constrained,
            method="arap",
            max_iterations=iterations,
            tolerance=0,
            keep_negative_weights=True,
        ).deform(expected[constrained], warm_start=False)
        their_error = abs(theirs - expected).max()
        our_error = abs(ours - expected).max()
        assert our_error <= their_error * 1.001 + 1e-9 * diagonal(vertices)


@pytest.mark.parametrize("method", METHODS)
def test_anchors_without_handles_keep_the_rest_shape(small_tube, method):
    vertices, faces, anchors, _ = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, [], method=method)
    assert abs(deformer.deform(np.empty((0, 3))) - vertices).max() <= 1e-10
    assert deformer.stats.max_residual == 0.0


def test_stats_describe_the_bind_and_the_latest_deform(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method="arap")
    stats = deformer.stats
    assert (stats.method, stats.weights, stats.constraints) == ("arap", "cotangent", "hard")
    assert stats.backend == "cholmod"
    assert stats.vertices == len(vertices) and stats.triangles == len(faces)
    assert stats.unknowns == len(vertices) - len(anchors) - len(handles)
    assert 0 < stats.factor_seconds <= stats.bind_seconds
    deformer.deform(twisted_targets(vertices, handles))
    assert stats.solve_seconds > 0 and stats.iterations >= 1
    assert stats.energy == stats.energy_history[-1]
    assert set(stats.as_dict()) >= {"factorizations", "bind_seconds", "iterations", "energy"}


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
