"""DeformOptions: every engine option, named once, with its default, its meaning and its check.

    options = DeformOptions(method="lse", soft_weight=2.0)   # validated here
    LaplacianDeformer(V, F, anchors, handles, options=options)
    options.replace(method="arap")                            # a new, validated copy

Each layer builds one of these — the CLI from its arguments, the Blender layer
from an object's settings and the add-on preferences, scripts from keyword
arguments — and a binding compares two of them to know whether it must be
rebuilt. Not every layer offers every option: ``OFFERED`` says, in this one
place, which options each layer lets its user set; the rest keep their
defaults there.
"""

import dataclasses
import math
import numbers

import numpy as np

from .solvers import BACKENDS

METHODS = ("naive", "lse", "arap")
WEIGHTS = ("cotangent", "uniform")
CONSTRAINTS = ("hard", "soft")
INITIAL_GUESSES = ("harmonic", "rest")
LSE_SOLVERS = ("auto", "direct", "iterative")
DRAG_MODELS = ("auto", "iterations", "subspace")

# A soft constraint's penalty soft_weight² ‖v′ − u‖² sits beside the
# row-normalized Laplacian's O(1) entries: far below this range the penalty no
# longer holds the mesh in place against rounding (the system is singular to
# working precision, translations go free); far above it the constraints are
# hard in all but name and the system's condition number grows as w².
SOFT_WEIGHT_RANGE = (1e-3, 1e3)


def _option(default, meaning, choices=None):
    return dataclasses.field(default=default, metadata={"meaning": meaning, "choices": choices})


@dataclasses.dataclass(frozen=True)
class DeformOptions:
    """The engine's options; invalid values raise ``ValueError`` on construction."""

    method: str = _option(
        "arap",
        "naive (the report's L̄ᵀL̄ normal equations), lse (Laplacian Surface Editing) "
        "or arap (As-Rigid-As-Possible)",
        METHODS,
    )
    weights: str = _option("cotangent", "Laplacian weights", WEIGHTS)
    constraints: str = _option(
        "hard", "hard (exact, eliminated) or soft (penalty soft_weight² ‖v′ − u‖²)", CONSTRAINTS
    )
    soft_weight: float = _option(1.0, "the penalty weight of soft constraints")
    backend: str = _option("auto", "the sparse Cholesky backend", BACKENDS)
    max_iterations: int = _option(
        200, "arap: most Newton iterations of a converged deform (a cap: the tolerance decides)"
    )
    tolerance: float = _option(
        1e-4,
        "arap: converged once no vertex moves by more than this fraction of the bounding-box "
        "diagonal in an iteration (0: run to the cap)",
    )
    scale_correction: bool = _option(True, "lse: give each transformed δᵢ its rest length back")
    initial_guess: str = _option(
        "harmonic",
        "arap: where a cold deform starts, harmonic (rotation-aware) or rest (as libigl)",
        INITIAL_GUESSES,
    )
    lbfgs_memory: int = _option(5, "arap: L-BFGS history (0: plain local/global iterations)")
    lse_solver: str = _option(
        "auto", "lse: direct (factor) or iterative (block PCG); auto by size", LSE_SOLVERS
    )
    keep_negative_weights: bool = _option(
        False, "arap, cotangent: keep obtuse angles' negative weights as libigl does"
    )
    drag_model: str = _option(
        "auto",
        "arap: a drag's interactive shape from full-size L-BFGS iterations, or from a reduced "
        "model built for the drags (subspace: far faster on large meshes, further from "
        "converged); auto: the reduced model from 15,000 unknown vertices",
        DRAG_MODELS,
    )

    def __post_init__(self):
        for field in dataclasses.fields(self):
            choices = field.metadata["choices"]
            value = getattr(self, field.name)
            if choices is not None and value not in choices:
                listed = ", ".join(repr(choice) for choice in choices)
                raise ValueError(f"unknown {field.name} {value!r}: expected one of {listed}")
        low, high = SOFT_WEIGHT_RANGE
        soft_weight = _number(self.soft_weight, "soft_weight")
        if not low <= soft_weight <= high:
            raise ValueError(
                f"soft_weight must lie in [{low:g}, {high:g}] (use hard constraints for "
                f"exact ones), got {soft_weight:g}"
            )
        tolerance = _number(self.tolerance, "tolerance")
        if tolerance < 0:
            raise ValueError(f"tolerance must be ≥ 0, got {tolerance}")
        # Frozen: normalize numpy scalars and whole floats to plain Python values.
        object.__setattr__(self, "soft_weight", soft_weight)
        object.__setattr__(self, "tolerance", tolerance)
        object.__setattr__(self, "max_iterations", _whole(self.max_iterations, "max_iterations", 1))
        object.__setattr__(self, "lbfgs_memory", _whole(self.lbfgs_memory, "lbfgs_memory", 0))
        for name in ("scale_correction", "keep_negative_weights"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"{name} must be True or False, got {value!r}")
            object.__setattr__(self, name, bool(value))

    @classmethod
    def from_keywords(cls, **keywords):
        """Options from keyword arguments, naming any that is not an option."""
        names = {field.name for field in dataclasses.fields(cls)}
        unknown = sorted(set(keywords) - names)
        if unknown:
            raise ValueError(
                f"unknown option(s) {', '.join(unknown)}: "
                f"expected some of {', '.join(sorted(names))}"
            )
        return cls(**keywords)

    def replace(self, **changes):
        """A validated copy with `changes` applied."""
        return dataclasses.replace(self, **changes)

    def as_dict(self):
        # Every field is a scalar: no deep copy (dataclasses.asdict's), which a live
        # update comparing its binding's options pays twice.
        return {field.name: getattr(self, field.name) for field in dataclasses.fields(self)}

    def relevant(self):
        """{name: value} of the options that change what this method computes.

        Two options with equal ``relevant()`` build the same deformer: a binding
        compares these to know whether a changed setting needs a rebuild (an
        ARAP-only setting changed on an ``lse`` binding does not).
        """
        return {
            name: value
            for name, value in self.as_dict().items()
            if name not in _RELEVANT_WHEN or _RELEVANT_WHEN[name](self)
        }


# When an option changes the result; an option not listed here always does.
_RELEVANT_WHEN = {
    "soft_weight": lambda options: options.constraints == "soft",
    "max_iterations": lambda options: options.method == "arap",
    "tolerance": lambda options: options.method == "arap",
    "initial_guess": lambda options: options.method == "arap",
    "lbfgs_memory": lambda options: options.method == "arap",
    "keep_negative_weights": lambda options: (
        options.method == "arap" and options.weights == "cotangent"
    ),
    "scale_correction": lambda options: options.method == "lse",
    "lse_solver": lambda options: options.method == "lse",
    "drag_model": lambda options: options.method == "arap" and options.constraints == "hard",
}


def meaning(name):
    """The one-line meaning of option `name`, for help texts and tooltips."""
    return DeformOptions.__dataclass_fields__[name].metadata["meaning"]


def default(name):
    """The default value of option `name`."""
    return DeformOptions.__dataclass_fields__[name].default


def choices(name):
    """The allowed values of option `name`, or None for a number or flag."""
    return DeformOptions.__dataclass_fields__[name].metadata["choices"]


# Which options each layer lets its user set; the others keep their defaults
# there. Scripts (``LaplacianDeformer``) take every option.
OFFERED = {
    "cli": (
        "method",
        "weights",
        "constraints",
        "soft_weight",
        "backend",
        "max_iterations",
        "tolerance",
        "scale_correction",
        "lse_solver",
        "keep_negative_weights",
    ),
    "blender": (
        "method",
        "weights",
        "constraints",
        "soft_weight",
        "backend",
        "max_iterations",
        "tolerance",
        "lse_solver",
        "keep_negative_weights",
        "drag_model",
    ),
}


def _number(value, name):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _whole(value, name, minimum):
    whole = (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value == int(value)
        and value >= minimum
    )
    if not whole:
        raise ValueError(f"{name} must be a whole number ≥ {minimum}, got {value!r}")
    return int(value)
