"""LaplacianDeformer: every method's invariants, exact constraints, roles, options and stats."""

import numpy as np
import pytest

from laplace_addon.core import DeformOptions, LaplacianDeformer
from laplace_addon.core.solvers import resolve_backend
from tests.meshes import (
    diagonal,
    read_botsch_case,
    tube,
    twisted_targets,
)

METHODS = ["naive", "lse", "arap"]
CONSTRAINTS = ["hard", "soft"]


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


@pytest.mark.parametrize("method", METHODS)
def test_anchors_without_handles_keep_the_rest_shape(small_tube, method):
    vertices, faces, anchors, _ = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, [], method=method)
    assert abs(deformer.deform(np.empty((0, 3))) - vertices).max() <= 1e-10
    assert deformer.stats.max_residual == 0.0


@pytest.mark.parametrize("method", METHODS)
def test_a_result_is_the_same_in_any_vertex_order(small_tube, method):
    # A tube's unknowns are one run of consecutive vertices, written by a slice;
    # shuffled, they are many runs, written through their entries.
    vertices, faces, anchors, handles = small_tube
    order = np.random.default_rng(0).permutation(len(vertices))  # new index → old
    new_index = np.argsort(order)
    in_order = LaplacianDeformer(vertices, faces, anchors, handles, method=method)
    shuffled = LaplacianDeformer(
        vertices[order], new_index[faces], new_index[anchors], new_index[handles], method=method
    )
    assert in_order._unknown_runs is not None and shuffled._unknown_runs is None
    targets = twisted_targets(vertices, handles, degrees=45)
    expected = in_order.deform(targets)
    result = shuffled.deform(targets)[new_index]
    assert np.abs(result - expected).max() <= 1e-9 * diagonal(vertices)


def test_stats_describe_the_bind_and_the_latest_deform(small_tube):
    vertices, faces, anchors, handles = small_tube
    deformer = LaplacianDeformer(vertices, faces, anchors, handles, method="arap")
    stats = deformer.stats
    assert (stats.method, stats.weights, stats.constraints) == ("arap", "cotangent", "hard")
    # ARAP's global step repeats its solves: auto factors it where solves are fast.
    assert stats.backend == resolve_backend("auto", solves="many")
    assert stats.vertices == len(vertices) and stats.triangles == len(faces)
    assert stats.unknowns == len(vertices) - len(anchors) - len(handles)
    assert 0 < stats.factor_seconds <= stats.bind_seconds
    deformer.deform(twisted_targets(vertices, handles))
    assert stats.solve_seconds > 0 and stats.iterations >= 1
    assert stats.energy == stats.energy_history[-1]
    assert set(stats.as_dict()) >= {"factorizations", "bind_seconds", "iterations", "energy"}


def test_options_and_keywords_bind_the_same_deformer(small_tube):
    vertices, faces, anchors, handles = small_tube
    targets = twisted_targets(vertices, handles)
    options = DeformOptions(method="lse", weights="uniform")
    by_options = LaplacianDeformer(vertices, faces, anchors, handles, options=options)
    by_keywords = LaplacianDeformer(
        vertices, faces, anchors, handles, method="lse", weights="uniform"
    )
    # The positional order before options existed: method, weights, roi, constraints, ...
    by_position = LaplacianDeformer(vertices, faces, anchors, handles, "lse", "uniform")
    assert by_options.options == by_keywords.options == by_position.options == options
    expected = by_keywords.deform(targets)
    np.testing.assert_array_equal(by_options.deform(targets), expected)
    np.testing.assert_array_equal(by_position.deform(targets), expected)
    assert by_position.method == "lse" and by_position.tolerance == options.tolerance


def test_keywords_apply_on_top_of_options(small_tube):
    vertices, faces, anchors, handles = small_tube
    options = DeformOptions(method="naive", weights="uniform")
    bound = LaplacianDeformer(vertices, faces, anchors, handles, options=options, method="lse")
    assert bound.options == options.replace(method="lse")
    assert bound.stats.method == "lse" and bound.stats.weights == "uniform"


@pytest.mark.parametrize(
    ("arguments", "keywords", "message"),
    [
        ((), {"colour": "red"}, "unknown option.*colour"),
        ((), {"options": {"method": "lse"}}, "options must be a DeformOptions"),
        (("arap",), {"method": "lse"}, "method both by position and by keyword"),
        (("arap",) * 15, {}, "at most 18 positional arguments"),
    ],
)
def test_bad_option_arguments_are_value_errors(small_tube, arguments, keywords, message):
    vertices, faces, anchors, handles = small_tube
    with pytest.raises(ValueError, match=message):
        LaplacianDeformer(vertices, faces, anchors, handles, *arguments, **keywords)
