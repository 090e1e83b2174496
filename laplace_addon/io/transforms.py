"""4 × 4 affine maps for handle motion, acting on homogeneous columns p' = M · [p, 1].

Rotations and scales turn about a given centre (the CLI uses the handle's rest
centroid); a handle's motion is the product of its steps in the order given,
the first applied first. ``apply_affine`` and the Rodrigues formula are the
engine's own (:mod:`laplace_addon.core.affine`, :mod:`laplace_addon.core.rotations`):
there is one of each in the package.
"""

import numpy as np

from ..core.affine import apply_affine
from ..core.rotations import rotation_from_vector

__all__ = [
    "AXES",
    "about",
    "apply_affine",
    "axis_vector",
    "rotation",
    "rotation_about",
    "translation",
]

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def translation(offset):
    """The (4, 4) map p ↦ p + offset."""
    matrix = np.identity(4)
    matrix[:3, 3] = np.asarray(offset, dtype=np.float64)
    return matrix


def about(linear, center):
    """The (4, 4) map p ↦ A (p − c) + c for a (3, 3) linear part A and centre c."""
    center = np.asarray(center, dtype=np.float64)
    matrix = np.identity(4)
    matrix[:3, :3] = linear
    matrix[:3, 3] = center - linear @ center
    return matrix


def axis_vector(axis):
    """A unit (3,) axis from "x", "y", "z" or three comma-separated numbers ("1,1,0")."""
    if isinstance(axis, str) and axis.lower() in AXES:
        return np.array(AXES[axis.lower()])
    try:
        vector = np.array([float(part) for part in str(axis).split(",")])
    except ValueError:
        vector = np.empty(0)
    if vector.shape != (3,) or not np.isfinite(vector).all():
        raise ValueError(f"rotation axis {axis!r} is not x, y, z or three numbers like 1,0,0")
    length = np.linalg.norm(vector)
    if length == 0:
        raise ValueError("rotation axis 0,0,0 has no direction")
    return vector / length


def rotation(axis, degrees):
    """The (3, 3) rotation by `degrees` about unit `axis` (right-handed, Rodrigues)."""
    vector = np.radians(degrees) * np.asarray(axis, dtype=np.float64)
    return rotation_from_vector(vector[None])[0]


def rotation_about(axis, degrees, center):
    """The (4, 4) turn by `degrees` about the line through `center` along `axis` (any length)."""
    axis = np.asarray(axis, dtype=np.float64)
    return about(rotation(axis / np.linalg.norm(axis), degrees), center)
