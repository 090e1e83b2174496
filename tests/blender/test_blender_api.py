"""deform_object: the scripting API, used without registering the add-on."""

import bpy
import numpy as np
import pytest
from mathutils import Euler, Matrix

import laplace_addon
from laplace_addon.blender import mesh_io
from laplace_addon.blender.checks import triangles_of
from laplace_addon.core import LaplacianDeformer
from laplace_addon.core.methods import arap as arap_method

from .conftest import make_strip


@pytest.fixture
def strip(empty_scene):
    assert not hasattr(bpy.types.Object, "laplace_deform")  # not registered
    return make_strip()


def test_deform_object_places_the_handle_and_keeps_the_anchors(strip):
    rest = mesh_io.read_positions(strip.data)
    fixed = mesh_io.vertex_group_indices(strip, "fixed")
    tip = mesh_io.vertex_group_indices(strip, "tip")
    turn = Matrix.Translation((0.5, 0.0, 1.0)) @ Euler((0.4, 0.0, 0.0)).to_matrix().to_4x4()

    info = laplace_addon.deform_object(strip, anchors="fixed", handles={"tip": turn})

    moved = mesh_io.read_positions(strip.data)
    expected = rest[tip] @ np.array(turn.to_3x3()).T + np.array(turn.translation)
    np.testing.assert_allclose(moved[tip], expected, atol=1e-5)
    np.testing.assert_allclose(moved[fixed], rest[fixed], atol=1e-6)
    assert info["vertices"] == len(rest) and info["method"] == "arap"
    assert info["anchors"] == len(fixed) and info["handles"] == {"tip": len(tip)}
    assert info["overlap"] == 0 and info["iterations"] >= 1 and info["max_residual"] < 1e-5
    assert info["backend"] in ("cholmod", "superlu") and info["stats"]["factorizations"] >= 1


def test_deform_object_twice_gives_the_same_mesh_and_keeps_the_rest(strip):
    rest = mesh_io.read_positions(strip.data)
    lift = {"tip": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.5], [0, 0, 0, 1]]}  # nested lists

    laplace_addon.deform_object(strip, "fixed", lift)
    first = mesh_io.read_positions(strip.data)
    laplace_addon.deform_object(strip, "fixed", lift)

    np.testing.assert_array_equal(mesh_io.read_positions(strip.data), first)
    np.testing.assert_array_equal(mesh_io.read_point_vectors(strip.data, ".laplace_rest"), rest)
    # The identity from the stored rest brings the rest shape back.
    laplace_addon.deform_object(strip, "fixed", {"tip": Matrix()})
    np.testing.assert_allclose(mesh_io.read_positions(strip.data), rest, atol=1e-6)


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_every_method_and_soft_constraints(strip, method):
    rest = mesh_io.read_positions(strip.data)
    tip = mesh_io.vertex_group_indices(strip, "tip")
    lift = {"tip": Matrix.Translation((0, 0, 1))}

    hard = laplace_addon.deform_object(strip, "fixed", lift, method=method, weights="uniform")
    hard_tip = mesh_io.read_positions(strip.data)[tip]
    soft = laplace_addon.deform_object(
        strip, "fixed", lift, method=method, constraints="soft", soft_weight=0.02
    )
    soft_tip = mesh_io.read_positions(strip.data)[tip]

    np.testing.assert_allclose(hard_tip, rest[tip] + [0, 0, 1], atol=1e-5)
    assert hard["max_residual"] < 1e-5
    # A weak penalty lets the bending stiffness pull the tip back below its target.
    assert soft["max_residual"] > 1e-3
    assert 0.5 < (soft_tip[:, 2] - rest[tip, 2]).mean() < 0.999


def test_region_of_interest_keeps_everything_outside_at_rest(strip):
    rest = mesh_io.read_positions(strip.data)
    x = rest[:, 0]
    mesh_io.set_vertex_group(strip, "near tip", np.flatnonzero(x > 0.0))

    laplace_addon.deform_object(
        strip, "fixed", {"tip": Matrix.Translation((0, 0, 1))}, roi="near tip"
    )

    moved = mesh_io.read_positions(strip.data)
    outside = x <= 0.0
    np.testing.assert_array_equal(moved[outside], rest[outside].astype(np.float32))
    assert np.abs(moved[~outside] - rest[~outside]).max() > 0.5


def test_solver_backend_choice(strip):
    info = laplace_addon.deform_object(
        strip, "fixed", {"tip": Matrix.Translation((0, 0, 1))}, backend="superlu"
    )
    assert info["backend"] == "superlu"


def test_lse_solver_choice_gives_the_same_mesh(strip):
    rest = mesh_io.read_positions(strip.data)
    turn = {
        "tip": Matrix.Translation((0.3, 0.0, 1.0)) @ Euler((0.5, 0.0, 0.0)).to_matrix().to_4x4()
    }
    results = {}
    for solver in ("direct", "iterative"):
        info = laplace_addon.deform_object(strip, "fixed", turn, method="lse", lse_solver=solver)
        assert info["lse_solver"] == info["stats"]["lse_solver"] == solver
        results[solver] = mesh_io.read_positions(strip.data)
    assert np.abs(results["direct"] - rest).max() > 0.5
    np.testing.assert_allclose(results["iterative"], results["direct"], atol=1e-5)
    # The preferences' choice when none is given: the defaults here (no add-on enabled).
    assert laplace_addon.deform_object(strip, "fixed", turn, method="lse")["lse_solver"] == "direct"


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"handles": "tip"}, "handles must be a dict"),
        (
            {"handles": {"tip": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]}},
            "projective",
        ),
        ({"handles": {"tip": Matrix.Identity(4)}, "iterations": None}, "whole number"),
        ({"handles": {"tip": Matrix.Identity(4)}, "soft_weight": 1e160}, "soft_weight"),
    ],
)
def test_bad_arguments_are_one_deform_error_and_leave_the_mesh(strip, arguments, message):
    rest = mesh_io.read_positions(strip.data)
    with pytest.raises(laplace_addon.DeformError, match=message):
        laplace_addon.deform_object(strip, anchors="fixed", **arguments)
    np.testing.assert_array_equal(mesh_io.read_positions(strip.data), rest)


def test_deform_object_defaults_are_converged(strip, monkeypatch):
    # The reference: 1000 L-BFGS iterations of the engine on the same mesh and targets.
    rest = mesh_io.read_positions(strip.data)
    fixed = mesh_io.vertex_group_indices(strip, "fixed")
    tip = mesh_io.vertex_group_indices(strip, "tip")
    turn = Matrix.Translation((0.0, 0.0, 1.0)) @ Euler((1.2, 0.0, 0.3)).to_matrix().to_4x4()

    info = laplace_addon.deform_object(strip, anchors="fixed", handles={"tip": turn})

    moved = mesh_io.read_positions(strip.data)
    assert info["stats"]["result"] == "converged" and info["stats"]["converged"]
    targets = rest[tip] @ np.array(turn.to_3x3()).T + np.array(turn.translation)
    triangles = triangles_of(strip)
    reference = LaplacianDeformer(rest, triangles, fixed, tip)
    monkeypatch.setattr(arap_method, "INTERACTIVE_ITERATIONS", 1000)
    expected = reference.deform(targets, interactive=True)
    diagonal = np.linalg.norm(np.ptp(rest, axis=0))
    error = np.linalg.norm(moved - expected, axis=1).max()
    assert error <= 1e-3 * diagonal
    # Today's drag budget is measurably off on the same edit: the comparison can fail.
    monkeypatch.setattr(arap_method, "INTERACTIVE_ITERATIONS", 10)
    dragged = reference.deform(targets, warm_start=False, interactive=True)
    assert np.linalg.norm(dragged - expected, axis=1).max() > 3 * error
