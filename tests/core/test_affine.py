"""Affine handle motions: the basis, and ``deform_affine`` against ``deform``."""

from types import SimpleNamespace

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, affine
from laplace_addon.core.affine import motion_basis, motion_coordinates, transformed
from tests.meshes import rotation, tube

METHODS = ["naive", "lse", "arap"]
CONSTRAINTS = ["hard", "soft"]


def random_transforms(count, seed=0, size=0.3):
    """`count` 4×4 affine maps near the identity (rotation, scale, shear, shift)."""
    rng = np.random.default_rng(seed)
    transforms = np.tile(np.eye(4), (count, 1, 1))
    for number in range(count):
        transforms[number, :3, :3] = rotation(rng.standard_normal(3), 40.0 * (number + 1))
    transforms[:, :3, :] += size * rng.standard_normal((count, 3, 4))
    return transforms


@pytest.fixture(scope="module")
def tube_with_groups():
    """A tube fixed at the bottom ring, with three handle groups on the top two rings."""
    vertices, faces, index = tube(rings=18, segments=12, height=6.0)
    handles = np.concatenate([index[-1], index[-2, :6]])
    groups = np.concatenate([np.zeros(6), np.ones(6), np.full(6, 2)]).astype(np.int64)
    return SimpleNamespace(
        vertices=vertices, faces=faces, anchors=index[0], handles=handles, groups=groups
    )


def bind(case, method, **options):
    return LaplacianDeformer(
        case.vertices, case.faces, case.anchors, case.handles, method=method,
        affine_groups=case.groups, **options,
    )  # fmt: skip


@pytest.mark.parametrize("dofs", [1, 3])
def test_the_basis_spans_each_groups_affine_displacement(dofs):
    rng = np.random.default_rng(3)
    points = rng.standard_normal((40, 3))
    groups = rng.integers(0, 4, len(points))
    transforms = random_transforms(4, seed=4)
    expected = transformed(points, groups, transforms) - points
    basis = motion_basis(points, groups, 4, dofs)
    coordinates = motion_coordinates(transforms, dofs)
    assert basis.shape == (dofs * 40, 16 * dofs)
    result = basis @ coordinates
    assert np.abs(result.reshape(40, 3) - expected).max() <= 1e-12


def test_transformed_applies_each_points_group_map():
    points = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    transforms = np.tile(np.eye(4), (2, 1, 1))
    transforms[1, :3, :3] = rotation([0, 0, 1], 90.0)
    transforms[1, :3, 3] = [0.0, 0.0, 5.0]
    moved = transformed(points, np.array([0, 1]), transforms)
    assert np.allclose(moved, [[1.0, 0.0, 0.0], [-2.0, 0.0, 5.0]], atol=1e-12)


@pytest.mark.parametrize("constraints", CONSTRAINTS)
@pytest.mark.parametrize("method", METHODS)
def test_deform_affine_is_deform_of_the_transformed_handles(tube_with_groups, method, constraints):
    case = tube_with_groups
    bound = bind(case, method, constraints=constraints)
    transforms = random_transforms(3)
    targets = transformed(case.vertices[case.handles], case.groups, transforms)
    expected = bound.deform(targets, warm_start=False)
    result = bound.deform_affine(transforms, warm_start=False)
    assert np.abs(result - expected).max() <= 1e-9 * np.abs(case.vertices).max()
    if method == "arap":
        assert bound.stats.affine_responses == 0  # nonlinear: always solved
    else:
        per_group = {"naive": 4, "lse": 4 + 12}[method]
        assert bound.stats.affine_responses == 3 * per_group


@pytest.mark.parametrize("method", ["naive", "lse"])
def test_affine_responses_replace_every_solve_after_bind(tube_with_groups, method, monkeypatch):
    case = tube_with_groups
    bound = bind(case, method)
    solves = []
    solver = bound._solver
    systems = [solver.system] if method == "naive" else [solver.naive.system, solver.system]
    for system in systems:
        original = system.factorization.solve
        monkeypatch.setattr(
            system.factorization,
            "solve",
            lambda rhs, original=original: solves.append(rhs.shape) or original(rhs),
        )
    for seed in range(5):
        bound.deform_affine(random_transforms(3, seed=seed))
    # naive: none at all; lse: only the scale correction's re-solve of the rescaled δ.
    assert len(solves) == (0 if method == "naive" else 5)
    assert bound.stats.factorizations == (1 if method == "naive" else 2)


@pytest.mark.parametrize("method", ["naive", "lse"])
def test_identity_maps_give_the_rest_shape_exactly(tube_with_groups, method):
    case = tube_with_groups
    bound = bind(case, method)
    assert np.array_equal(bound.deform_affine(np.tile(np.eye(4), (3, 1, 1))), case.vertices)


def test_moving_only_one_group_moves_the_others_handles_not_at_all(tube_with_groups):
    case = tube_with_groups
    bound = bind(case, "naive")
    transforms = np.tile(np.eye(4), (3, 1, 1))
    transforms[1, :3, 3] = [0.0, 0.5, 0.2]
    result = bound.deform_affine(transforms)
    assert np.array_equal(
        result[case.handles[case.groups != 1]], case.vertices[case.handles[case.groups != 1]]
    )
    assert np.allclose(
        result[case.handles[case.groups == 1]],
        case.vertices[case.handles[case.groups == 1]] + [0, 0.5, 0.2],
    )


def test_beyond_the_memory_budget_deform_affine_solves_instead(tube_with_groups, monkeypatch):
    case = tube_with_groups
    monkeypatch.setattr(affine, "AFFINE_RESPONSE_BYTES", 0)
    bound = bind(case, "lse")
    assert bound.stats.affine_responses == 0
    transforms = random_transforms(3, seed=7)
    expected = bound.deform(transformed(case.vertices[case.handles], case.groups, transforms))
    assert np.abs(bound.deform_affine(transforms) - expected).max() <= 1e-12


def test_three_by_four_maps_are_accepted(tube_with_groups):
    case = tube_with_groups
    bound = bind(case, "naive")
    transforms = random_transforms(3, seed=2)
    assert np.array_equal(bound.deform_affine(transforms[:, :3]), bound.deform_affine(transforms))


@pytest.mark.parametrize(
    ("groups", "message"),
    [
        (np.zeros(5, dtype=np.int64), "18 integer group numbers"),
        (np.zeros(18), "integer group numbers"),
        (np.full(18, -1), "≥ 0"),
    ],
)
def test_bad_affine_groups_are_refused(tube_with_groups, groups, message):
    case = tube_with_groups
    with pytest.raises(ValueError, match=message):
        LaplacianDeformer(
            case.vertices, case.faces, case.anchors, case.handles, affine_groups=groups
        )


def test_bad_transforms_are_refused(tube_with_groups):
    case = tube_with_groups
    bound = bind(case, "naive")
    with pytest.raises(ValueError, match=r"shape \(3, 4, 4\) or \(3, 3, 4\)"):
        bound.deform_affine(np.tile(np.eye(4), (2, 1, 1)))
    broken = np.tile(np.eye(4), (3, 1, 1))
    broken[0, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        bound.deform_affine(broken)
    unbound = LaplacianDeformer(
        case.vertices, case.faces, case.anchors, case.handles, method="naive"
    )
    with pytest.raises(ValueError, match="affine_groups"):
        unbound.deform_affine(np.tile(np.eye(4), (3, 1, 1)))


def test_projective_maps_are_refused(tube_with_groups):
    case = tube_with_groups
    bound = bind(case, "naive")
    transforms = np.tile(np.eye(4), (3, 1, 1))
    transforms[2, 3, 2] = 1.0  # bottom row 0 0 1 1: its last row would be ignored
    with pytest.raises(ValueError, match=r"transform 2 is projective, not affine"):
        bound.deform_affine(transforms)
    transforms[2, 3] = [0.0, 0.0, 0.0, 2.0]  # a homogeneous scale is no affine map either
    with pytest.raises(ValueError, match="projective"):
        bound.deform_affine(transforms)
