"""DeformOptions: one validated record of every engine option."""

import dataclasses

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, options
from laplace_addon.core.options import DeformOptions

from ..meshes import tube


def test_defaults_are_the_documented_ones():
    defaults = DeformOptions()
    assert defaults.method == "arap"
    assert defaults.weights == "cotangent"
    assert defaults.constraints == "hard"
    assert defaults.backend == "auto"
    for field in dataclasses.fields(DeformOptions):
        assert options.default(field.name) == getattr(defaults, field.name)
        assert options.meaning(field.name)


def test_the_drag_models_meaning_names_the_threshold_auto_uses():
    # The meaning (the CLI's and Blender's help) cannot import the solver it describes.
    from laplace_addon.core.methods.arap import SUBSPACE_FROM

    assert DeformOptions().drag_model == "auto"
    assert f"{SUBSPACE_FROM:,} unknown vertices" in options.meaning("drag_model")


@pytest.mark.parametrize(
    "bad",
    [
        {"method": "laplace"},
        {"weights": "mean-value"},
        {"backend": "mumps"},
        {"max_iterations": None},
        {"max_iterations": 0},
        {"max_iterations": 2.5},
        {"max_iterations": float("inf")},
        {"lbfgs_memory": -1},
        {"tolerance": -1e-3},
        {"tolerance": float("nan")},
        {"soft_weight": 0.0},
        {"soft_weight": 1e160},
        {"soft_weight": "1"},
        {"scale_correction": 1},
        {"keep_negative_weights": "yes"},
    ],
)
def test_invalid_values_are_refused_with_their_name(bad):
    (name,) = bad
    with pytest.raises(ValueError, match=name):
        DeformOptions(**bad)


def test_numpy_scalars_and_whole_floats_become_plain_values():
    made = DeformOptions(
        max_iterations=np.int64(7),
        lbfgs_memory=3.0,
        soft_weight=np.float32(2.0),
        scale_correction=np.bool_(False),
    )
    assert type(made.max_iterations) is int and made.max_iterations == 7
    assert type(made.lbfgs_memory) is int and made.lbfgs_memory == 3
    assert type(made.soft_weight) is float and made.soft_weight == 2.0
    assert made.scale_correction is False


def test_from_keywords_names_the_unknown_option():
    with pytest.raises(ValueError, match="iterations"):
        DeformOptions.from_keywords(iterations=5)


def test_replace_validates_and_compares_by_value():
    base = DeformOptions(method="lse")
    assert base.replace(method="lse") == base
    assert base.replace(method="naive") != base
    with pytest.raises(ValueError, match="method"):
        base.replace(method="x")
    with pytest.raises(dataclasses.FrozenInstanceError):
        base.method = "naive"


def test_every_offered_option_exists():
    names = {field.name for field in dataclasses.fields(DeformOptions)}
    for layer, offered in options.OFFERED.items():
        assert set(offered) <= names, layer


def _irrelevant_changes(options_):
    """For each option left out of ``relevant()``, `options_` with only that option changed."""
    changed = {
        "soft_weight": 7.0,
        "max_iterations": 3,
        "tolerance": 0.5,
        "initial_guess": "rest",
        "lbfgs_memory": 0,
        "keep_negative_weights": True,
        "scale_correction": False,
        "lse_solver": "iterative",
        "drag_model": "subspace",
    }
    left_out = set(options_.as_dict()) - set(options_.relevant())
    assert left_out <= set(changed)
    return {name: options_.replace(**{name: changed[name]}) for name in sorted(left_out)}


@pytest.mark.parametrize(
    ("method", "weights", "constraints"),
    [
        ("naive", "cotangent", "hard"),
        ("lse", "cotangent", "soft"),
        ("arap", "uniform", "hard"),
        ("arap", "cotangent", "hard"),
    ],
)
def test_options_left_out_of_relevant_do_not_change_the_result(method, weights, constraints):
    # The oracle is the engine: an option relevant() leaves out must give the same
    # deformation to rounding, or a binding that skips a rebuild would show a stale result.
    vertices, faces, _ = tube(rings=12, segments=8, height=4.0)
    z = vertices[:, 2]
    anchors, handles = np.flatnonzero(z < z.min() + 1e-9), np.flatnonzero(z > z.max() - 1e-9)
    targets = vertices[handles] + [0.8, 0.0, -0.3]
    base = DeformOptions(method=method, weights=weights, constraints=constraints)

    def deformed(options_):
        deformer = LaplacianDeformer(vertices, faces, anchors, handles, **options_.as_dict())
        return deformer.deform(targets, warm_start=False)

    expected = deformed(base)
    changes = _irrelevant_changes(base)
    assert changes or method == "arap", "naive and lse leave out the ARAP options"
    for name, changed in changes.items():
        assert changed.relevant() == base.relevant(), name
        np.testing.assert_allclose(deformed(changed), expected, atol=1e-9, err_msg=name)


def test_relevant_keeps_what_the_method_uses():
    arap = DeformOptions(method="arap")
    assert {"max_iterations", "tolerance", "keep_negative_weights"} <= set(arap.relevant())
    assert "max_iterations" not in DeformOptions(method="lse").relevant()
    assert "lse_solver" in DeformOptions(method="lse").relevant()
    assert "soft_weight" in DeformOptions(constraints="soft").relevant()
    assert "keep_negative_weights" not in arap.replace(weights="uniform").relevant()
    assert "drag_model" in arap.relevant()
    assert "drag_model" not in arap.replace(constraints="soft").relevant()
    # A change that matters is seen.
    assert arap.replace(max_iterations=3).relevant() != arap.relevant()
