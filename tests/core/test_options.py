"""DeformOptions: one validated record of every engine option."""

import dataclasses

import numpy as np
import pytest

from laplace_addon.core import options
from laplace_addon.core.options import DeformOptions


def test_defaults_are_the_documented_ones():
    defaults = DeformOptions()
    assert defaults.method == "arap"
    assert defaults.weights == "cotangent"
    assert defaults.constraints == "hard"
    assert defaults.backend == "auto"
    for field in dataclasses.fields(DeformOptions):
        assert options.default(field.name) == getattr(defaults, field.name)
        assert options.meaning(field.name)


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
