"""LSE (methods/lse.py): the scale correction, the rotation invariance naive lacks, and the
block-PCG solver (``lse_solver="iterative"``) against the direct factor."""

from types import SimpleNamespace

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, affine
from laplace_addon.core.methods import lse
from tests.core.test_affine import random_transforms
from tests.meshes import diagonal, grid, read_botsch_case, rotation, tube, twisted_targets

CONSTRAINTS = ["hard", "soft"]
# What the solver's relative residual of 1e-12 gives on meshes this small.
AGREEMENT = 1e-8


@pytest.fixture(scope="module")
def grouped_tube():
    """A 1200-vertex tube fixed at the bottom ring, moved by the top ring and a middle one."""
    vertices, faces, index = tube(rings=60, segments=20, height=10.0)
    handles = np.concatenate([index[-1], index[30]])
    groups = np.repeat([0, 1], 20)
    turn = np.eye(4)
    turn[:3, :3] = rotation([0, 1, 0], 40.0)
    turn[:3, 3] = [2.0, 0.0, -1.0]
    return SimpleNamespace(
        vertices=vertices,
        faces=faces,
        anchors=index[0],
        handles=handles,
        groups=groups,
        transforms=np.stack([turn, random_transforms(1, seed=4)[0]]),
    )


def bind(case, lse_solver, **options):
    options.setdefault("affine_groups", case.groups)
    return LaplacianDeformer(
        case.vertices,
        case.faces,
        case.anchors,
        case.handles,
        method="lse",
        lse_solver=lse_solver,
        **options,
    )


def targets_of(case):
    rest = case.vertices[case.handles]
    transforms = case.transforms[case.groups]
    return np.einsum("hij,hj->hi", transforms[:, :3, :3], rest) + transforms[:, :3, 3]


@pytest.mark.parametrize("scale_correction", [True, False])
@pytest.mark.parametrize("constraints", CONSTRAINTS)
def test_iterative_agrees_with_direct(grouped_tube, constraints, scale_correction):
    case = grouped_tube
    options = {"constraints": constraints, "scale_correction": scale_correction}
    direct, iterative = bind(case, "direct", **options), bind(case, "iterative", **options)
    assert (direct.stats.lse_solver, iterative.stats.lse_solver) == ("direct", "iterative")
    assert iterative.stats.bind_cg_iterations > 0
    size = diagonal(case.vertices)
    by_targets = direct.deform(targets_of(case))
    assert np.abs(iterative.deform(targets_of(case)) - by_targets).max() <= AGREEMENT * size
    assert iterative.stats.cg_iterations > 0
    by_maps = direct.deform_affine(case.transforms)
    assert np.abs(iterative.deform_affine(case.transforms) - by_maps).max() <= AGREEMENT * size
    assert iterative.stats.cg_iterations == 0, "the affine responses need no solve"
    assert np.abs(by_targets - case.vertices).max() > 0.1 * size, "the motion is no small one"


def test_iterative_lse_factors_only_the_naive_system(grouped_tube):
    # The naive factor is the preconditioner and, with it, the scale correction's solver.
    assert bind(grouped_tube, "iterative").stats.factorizations == 1
    assert bind(grouped_tube, "iterative", scale_correction=False).stats.factorizations == 1
    assert bind(grouped_tube, "direct").stats.factorizations == 2


def test_hard_constraints_hold_exactly_and_unmoved_handles_give_the_rest_shape(grouped_tube):
    case = grouped_tube
    solver = bind(case, "iterative")
    targets = targets_of(case)
    moved = solver.deform(targets)
    assert np.array_equal(moved[case.handles], targets)
    assert np.array_equal(moved[case.anchors], case.vertices[case.anchors])
    assert solver.stats.max_residual == 0.0
    # After a drag, back at rest: the rest shape to the last bit, not a CG iterate.
    assert np.array_equal(solver.deform(case.vertices[case.handles]), case.vertices)
    assert np.array_equal(solver.deform_affine(np.tile(np.eye(4), (2, 1, 1))), case.vertices)


@pytest.mark.parametrize("constraints", CONSTRAINTS)
def test_soft_constraints_keep_the_rest_shape_when_nothing_moves(grouped_tube, constraints):
    case = grouped_tube
    solver = bind(case, "iterative", constraints=constraints)
    solver.deform(targets_of(case))
    assert np.array_equal(solver.deform(case.vertices[case.handles]), case.vertices)


def test_a_warm_start_saves_iterations_and_changes_the_result_only_within_tolerance(grouped_tube):
    case = grouped_tube
    solver = bind(case, "iterative")
    solver.deform(targets_of(case))
    nudged = targets_of(case) + np.array([0.0, 0.01, 0.0])
    warm = solver.deform(nudged)
    warm_iterations = solver.stats.cg_iterations
    cold = solver.deform(nudged, warm_start=False)
    assert 0 < warm_iterations < solver.stats.cg_iterations
    assert np.abs(warm - cold).max() <= AGREEMENT * diagonal(case.vertices)


@pytest.mark.parametrize("degrees", [10, 30])
def test_rotating_the_bar_costs_lse_the_same_error_with_either_solver(degrees):
    vertices, faces, labels, _ = read_botsch_case("bar")
    constrained = np.flatnonzero(labels != 1)
    center = vertices.mean(axis=0)
    expected = (vertices - center) @ rotation([1, 0, 0], degrees).T + center
    errors = {}
    for solver in ("direct", "iterative"):
        bound = LaplacianDeformer(vertices, faces, [], constrained, method="lse", lse_solver=solver)
        errors[solver] = abs(bound.deform(expected[constrained]) - expected).max()
    # The linearized similarities' error (~1e-3 of the size at 10°) is the same to rounding.
    assert errors["direct"] > 1e-4 * diagonal(vertices)
    assert abs(errors["iterative"] - errors["direct"]) <= AGREEMENT * diagonal(vertices)


def test_auto_solves_iteratively_from_the_threshold_of_unknown_vertices(grouped_tube, monkeypatch):
    case = grouped_tube
    unknowns = len(case.vertices) - len(case.anchors) - len(case.handles)
    assert bind(case, "auto").stats.lse_solver == "direct"  # far below the real threshold
    monkeypatch.setattr(lse, "LSE_ITERATIVE_FROM", unknowns)
    assert bind(case, "auto").stats.lse_solver == "iterative"
    monkeypatch.setattr(lse, "LSE_ITERATIVE_FROM", unknowns + 1)
    assert bind(case, "auto").stats.lse_solver == "direct"
    # The region of interest, not the mesh, is what counts.
    monkeypatch.setattr(lse, "LSE_ITERATIVE_FROM", unknowns)
    roi = np.arange(len(case.vertices) // 2)
    assert bind(case, "auto", roi=roi).stats.lse_solver == "direct"


def test_auto_solves_directly_when_the_affine_responses_would_not_be_kept(
    grouped_tube, monkeypatch
):
    # Every update of such a binding is a solve: a back-substitution, not CG.
    case = grouped_tube
    monkeypatch.setattr(lse, "LSE_ITERATIVE_FROM", 1)
    assert bind(case, "auto").stats.lse_solver == "iterative"
    monkeypatch.setattr(affine, "AFFINE_RESPONSE_BYTES", 1024)
    bound = bind(case, "auto")
    assert bound.stats.lse_solver == "direct" and bound.stats.affine_responses == 0
    # Without groups there are no responses to keep: every deform solves either way.
    ungrouped = bind(case, "auto", affine_groups=None)
    assert ungrouped.stats.lse_solver == "iterative"
    # An explicit choice is kept.
    assert bind(case, "iterative").stats.lse_solver == "iterative"


def test_other_methods_report_no_lse_solver(grouped_tube):
    case = grouped_tube
    for method in ("naive", "arap"):
        bound = LaplacianDeformer(
            case.vertices, case.faces, case.anchors, case.handles, method=method
        )
        assert bound.stats.lse_solver == ""


@pytest.mark.parametrize("value", ["cg", "Iterative", None, 1])
def test_unknown_lse_solver_values_raise(grouped_tube, value):
    with pytest.raises(ValueError, match="unknown lse_solver"):
        bind(grouped_tube, value)


def test_no_convergence_within_the_cap_falls_back_to_the_direct_solver(grouped_tube, monkeypatch):
    # The Botsch–Sorkine plane failed after 70 s instead of giving its answer.
    case = grouped_tube
    expected = bind(case, "direct").deform(targets_of(case), warm_start=False)
    monkeypatch.setattr(lse, "LSE_MAX_ITERATIONS", 3)
    at_bind = bind(case, "iterative")  # the affine responses are solved at bind
    assert at_bind.stats.lse_solver == "direct" and at_bind.stats.factorizations == 2
    at_deform = LaplacianDeformer(
        case.vertices, case.faces, case.anchors, case.handles, method="lse", lse_solver="iterative"
    )
    assert at_deform.stats.lse_solver == "iterative"
    for bound in (at_bind, at_deform):
        moved = bound.deform(targets_of(case), warm_start=False)
        assert bound.stats.lse_solver == "direct"
        assert np.abs(moved - expected).max() <= AGREEMENT * diagonal(case.vertices)


def test_the_naive_responses_lay_out_as_lse_responses_one_axis_at_a_time():
    naive = np.random.default_rng(0).standard_normal((5, 8))  # 5 unknowns, 2 groups
    guess = lse.per_axis_responses(naive, 2)
    assert guess.shape == (15, 24)
    for group in range(2):
        for axis in range(3):
            for entry in range(4):
                column = guess[:, 12 * group + 4 * axis + entry]
                assert np.array_equal(column[axis::3], naive[:, 4 * group + entry])
                assert not np.delete(column.reshape(5, 3), axis, axis=1).any()


def test_the_naive_responses_start_the_bind_closer_than_zero(grouped_tube, monkeypatch):
    guessed = bind(grouped_tube, "iterative")
    monkeypatch.setattr(lse, "per_axis_responses", lambda responses, count: None)
    from_zero = bind(grouped_tube, "iterative")
    assert 0 < guessed.stats.bind_cg_iterations < from_zero.stats.bind_cg_iterations
    size = diagonal(grouped_tube.vertices)
    moved, transforms = guessed.deform_affine(grouped_tube.transforms), grouped_tube.transforms
    assert np.abs(moved - from_zero.deform_affine(transforms)).max() <= AGREEMENT * size


def test_lse_without_scale_correction_is_one_factorization(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="lse", scale_correction=False
    )
    for degrees in np.linspace(0, 90, 10):
        deformer.deform(twisted_targets(vertices, handles, degrees=degrees))
    assert deformer.stats.factorizations == 1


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


def bowtie():
    """Two 4×4 grids meeting at one vertex (0), the second point-mirrored."""
    first, faces = grid(4, 4)
    vertices = np.concatenate([first, (first @ np.diag([-1.0, -1.0, 1.0]))[1:]])
    second = np.where(faces == 0, 0, faces + 15)[:, ::-1]
    return vertices, np.concatenate([faces, second])


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
@pytest.mark.parametrize("lse_solver", ["direct", "iterative"])
def test_a_wing_held_only_at_a_bowtie_vertex_is_refused_by_every_solver(lse_solver, backend):
    # The free wing turns and scales about the shared vertex: the system is
    # singular, and every solver returned a different wrong shape without error.
    vertices, faces = bowtie()
    anchors, handles = np.array([3, 12, 15]), np.array([5, 6, 9, 10])
    with pytest.raises(ValueError, match="holding each movable part"):
        LaplacianDeformer(
            vertices, faces, anchors, handles, method="lse", lse_solver=lse_solver, backend=backend
        )
    # Held on both wings, the same mesh binds and meets its constraints.
    held = np.concatenate([anchors, [18, 27, 30]])
    bound = LaplacianDeformer(vertices, faces, held, handles, method="lse", backend=backend)
    moved = bound.deform(vertices[handles] + [0.0, 0.0, 0.3])
    assert bound.stats.max_residual <= 1e-12 and moved[:, 2].min() >= 0.0
    assert moved[:, 2].max() <= 0.3 + 1e-9
