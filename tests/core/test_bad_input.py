"""Bad input is a clear ValueError at bind or deform, never a NaN or a singular solve."""

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer
from laplace_addon.core.validation import in_single_precision, repeats_an_index
from tests.meshes import grid, tube


@pytest.fixture(scope="module")
def mesh():
    vertices, faces, index = tube(rings=8, segments=6)
    return vertices, faces, index[0], index[-1]


def bind(mesh, **changes):
    vertices, faces, anchors, handles = mesh
    arguments = {"vertices": vertices, "triangles": faces, "anchors": anchors, "handles": handles}
    arguments.update(changes)
    return LaplacianDeformer(**arguments)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"anchors": [], "handles": []}, "no constraints"),
        ({"anchors": [0, 10_000]}, r"anchors index vertices 0\.\.10000, outside 0\.\.47"),
        ({"handles": [-1, 3]}, r"handles index vertices -1\.\.3"),
        ({"triangles": np.array([[0, 1, 99]])}, r"triangles index vertices 0\.\.99"),
        ({"anchors": [0, 1, 2], "handles": [2, 40]}, "both anchor and handle"),
        ({"handles": [40, 41, 40]}, "handles repeats vertex 40"),
        ({"vertices": np.zeros((48, 2))}, r"vertices must have shape \(n, 3\), got \(48, 2\)"),
        ({"vertices": np.zeros((0, 3))}, "vertices is empty"),
        ({"triangles": np.zeros((4, 4), dtype=int)}, r"triangles must have shape \(m, 3\)"),
        ({"triangles": np.zeros((4, 3))}, "integer vertex indices"),
        ({"anchors": np.array([0.5, 1.0])}, "anchors must hold integer"),
        ({"anchors": np.array([True, False])}, "anchors must hold integer"),
        ({"anchors": np.array([[0, 1]])}, "anchors must be a 1-D list"),
        ({"method": "magic"}, "unknown method 'magic'"),
        ({"weights": "mean-value"}, "unknown weights 'mean-value'"),
        ({"constraints": "firm"}, "unknown constraints 'firm'"),
        ({"backend": "mkl"}, "unknown backend 'mkl'"),
        ({"constraints": "soft", "soft_weight": 0.0}, r"soft_weight must lie in \[0.001, 1000\]"),
        ({"soft_weight": float("nan")}, "soft_weight must be finite"),
        ({"max_iterations": 0}, "max_iterations must be a whole number"),
        ({"max_iterations": 2.5}, "max_iterations must be a whole number"),
        ({"tolerance": -1e-3}, "tolerance must be ≥ 0"),
        ({"lbfgs_memory": -1}, "lbfgs_memory must be a whole number"),
        ({"initial_guess": "random"}, "unknown initial_guess 'random'"),
        ({"roi": [0, 100]}, r"roi index vertices 0\.\.100"),
        ({"handles": "tip"}, "handles must be a list of vertex indices, got the str 'tip'"),
        ({"anchors": {"fixed": 1}}, "anchors must be a list of vertex indices, got the dict"),
        (
            {"handles": np.array([2**63 + 5], dtype=np.uint64)},
            "handles index vertices 9223372036854775813",
        ),
        (
            {"triangles": np.array([[0, 1, 2**63 + 1]], dtype=np.uint64)},
            "triangles index vertices 0..9223372036854775809",
        ),
    ],
)
def test_bad_arguments_are_value_errors(mesh, changes, message):
    with pytest.raises(ValueError, match=message):
        bind(mesh, **changes)


def test_non_finite_coordinates_are_a_value_error(mesh):
    vertices = mesh[0].copy()
    vertices[5, 1] = np.nan
    vertices[9, 2] = np.inf
    with pytest.raises(ValueError, match=r"2 non-finite row\(s\) \(NaN or inf\), first at index 5"):
        bind(mesh, vertices=vertices)


@pytest.mark.parametrize(
    ("targets", "message"),
    [
        (np.zeros((5, 3)), r"handle targets must have shape \(6, 3\), got \(5, 3\)"),
        (np.zeros(18), r"got \(18,\)"),
        (np.full((6, 3), np.nan), "NaN or inf"),
    ],
)
def test_bad_targets_are_value_errors_and_leave_the_deformer_usable(mesh, targets, message):
    deformer = bind(mesh, method="arap")
    with pytest.raises(ValueError, match=message):
        deformer.deform(targets)
    vertices, _, _, handles = mesh
    np.testing.assert_allclose(deformer.deform(vertices[handles]), vertices, atol=1e-10)


def test_lse_refuses_a_part_held_only_by_collinear_constraints():
    vertices, faces = grid(6, 6)
    handles = np.arange(6)  # one straight row of the grid: rotation about it is free
    with pytest.raises(ValueError, match="non-collinear"):
        LaplacianDeformer(vertices, faces, [], handles, method="lse")
    # The other methods have no such null space.
    for method in ("naive", "arap"):
        deformer = LaplacianDeformer(vertices, faces, [], handles, method=method)
        assert np.isfinite(deformer.deform(vertices[handles] + 1.0)).all()


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
@pytest.mark.parametrize("constraints", ["hard", "soft"])
def test_a_motion_too_far_for_float64_is_one_error_without_warnings(mesh, method, constraints):
    # 1e250 mesh sizes away, the energies' squares overflow: numpy printed its
    # warnings and the result held inf; now the solve stops with one message.
    vertices, _, _, handles = mesh
    deformer = bind(mesh, method=method, constraints=constraints)
    far = vertices[handles] * 3.0 + 1e250
    try:
        moved = deformer.deform(far)
    except ValueError as error:
        assert "too far to solve in floating point" in str(error)
    else:
        assert np.isfinite(moved).all()
        assert deformer.stats.max_residual < np.inf
    np.testing.assert_allclose(deformer.deform(vertices[handles]), vertices, atol=1e-10)
    for shift in (1e8, 1e100):
        assert np.isfinite(deformer.deform(vertices[handles] + shift)).all()


def test_triangles_repeating_an_index_are_found_in_any_corner():
    triangles = np.array([[0, 1, 2], [3, 3, 4], [5, 6, 5], [7, 8, 8], [9, 9, 9]])
    np.testing.assert_array_equal(repeats_an_index(triangles), [False, True, True, True, True])


def test_in_single_precision_refuses_what_float32_cannot_hold():
    positions = np.array([[1.0, -2.5, 3.0e38], [0.0, 1e-50, -7.0]])
    single = in_single_precision(positions)
    assert single.dtype == np.float32 and single.flags.c_contiguous
    np.testing.assert_array_equal(single, positions.astype(np.float32))
    for bad in (np.nan, np.inf, 1e39, -3.5e38):
        spoiled = positions.copy()
        spoiled[1, 2] = bad
        assert in_single_precision(spoiled) is None
