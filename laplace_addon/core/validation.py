"""Input checks at the engine's boundary.

Every public entry point funnels its arrays through these functions, so a bad
argument fails early with a ``ValueError`` that names what was received rather
than surfacing later as a singular factorization or a NaN.
"""

import numpy as np

# A 4×4 affine map's bottom row is (0, 0, 0, 1); anything further from it than
# rounding is a projective map, which moving points by their first three rows
# would silently misapply.
_AFFINE_BOTTOM_TOLERANCE = 1e-9


def as_vertices(vertices, name="vertices"):
    """Return `vertices` as a C-contiguous (n, 3) float64 array of finite values."""
    array = np.asarray(vertices, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty")
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{name} has {int(bad.sum())} non-finite row(s) (NaN or inf), first at index {first}"
        )
    return np.ascontiguousarray(array)


def in_single_precision(positions):
    """`positions` (n, 3) as float32, as Blender stores them; None if any is not finite there.

    NaN and inf, and also values finite in double precision but beyond single's
    range (3.4e38), which single precision would hold as infinite.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        single = np.ascontiguousarray(positions, dtype=np.float32)
    return single if np.isfinite(single).all() else None


def as_triangles(triangles, vertex_count):
    """Return `triangles` as an (m, 3) int64 array whose indices lie in [0, vertex_count)."""
    array = np.asarray(triangles)
    if array.size == 0:
        return np.empty((0, 3), dtype=np.int64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"triangles must have shape (m, 3), got {array.shape}")
    if not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"triangles must hold integer vertex indices, got dtype {array.dtype}")
    low, high = int(array.min()), int(array.max())  # before a uint64 cast could wrap
    if low < 0 or high >= vertex_count:
        raise ValueError(f"triangles index vertices {low}..{high}, outside 0..{vertex_count - 1}")
    return np.ascontiguousarray(array.astype(np.int64, copy=False))


def repeats_an_index(triangles):
    """(m,) bool: which triangles of an (m, 3) array name one vertex twice (no area, no edge)."""
    return (
        (triangles[:, 0] == triangles[:, 1])
        | (triangles[:, 1] == triangles[:, 2])
        | (triangles[:, 2] == triangles[:, 0])
    )


def as_indices(indices, vertex_count, name, unique=False):
    """Return a 1-D int64 array of vertex indices in [0, vertex_count).

    With ``unique=True`` a repeated index is an error (each handle index owns one
    row of the targets array); otherwise repeats are merged and the result sorted.
    """
    if indices is None:
        return np.empty(0, dtype=np.int64)
    if isinstance(indices, str | bytes | dict):
        raise ValueError(
            f"{name} must be a list of vertex indices, got the {type(indices).__name__} "
            f"{_shown(indices)}"
        )
    array = np.asarray(indices)
    if array.size == 0:
        return np.empty(0, dtype=np.int64)
    if array.ndim != 1:
        raise ValueError(f"{name} must be a 1-D list of vertex indices, got shape {array.shape}")
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"{name} must hold integer vertex indices, got dtype {array.dtype}")
    # Bounds before the cast: a uint64 index of 2⁶³ or more would wrap negative.
    low, high = int(array.min()), int(array.max())
    if low < 0 or high >= vertex_count:
        raise ValueError(f"{name} index vertices {low}..{high}, outside 0..{vertex_count - 1}")
    array = array.astype(np.int64, copy=False)
    if unique:
        distinct, counts = np.unique(array, return_counts=True)
        if (counts > 1).any():
            raise ValueError(f"{name} repeats vertex {int(distinct[counts > 1][0])}")
        return np.ascontiguousarray(array)
    return np.unique(array)


def as_targets(targets, handle_count):
    """Return handle targets as a (handle_count, 3) float64 array of finite values."""
    array = np.asarray(targets, dtype=np.float64)
    if handle_count == 0 and array.size == 0:
        return np.empty((0, 3), dtype=np.float64)
    if array.shape != (handle_count, 3):
        raise ValueError(f"handle targets must have shape ({handle_count}, 3), got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError("handle targets contain NaN or inf")
    return np.ascontiguousarray(array)


def as_transforms(transforms, count):
    """Return `count` affine maps as a (count, 4, 4) or (count, 3, 4) finite float64 array."""
    array = np.asarray(transforms, dtype=np.float64)
    if array.ndim != 3 or array.shape[0] != count or array.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(
            f"transforms must have shape ({count}, 4, 4) or ({count}, 3, 4), got {array.shape}"
        )
    if not np.isfinite(array).all():
        raise ValueError("transforms contain NaN or inf")
    if array.shape[1] == 4:
        bottom = array[:, 3] - [0.0, 0.0, 0.0, 1.0]
        projective = np.flatnonzero(np.abs(bottom).max(axis=1) > _AFFINE_BOTTOM_TOLERANCE)
        if len(projective):
            first = int(projective[0])
            raise ValueError(
                f"transform {first} is projective, not affine: its bottom row is "
                f"{np.array2string(array[first, 3], precision=6)}, not [0 0 0 1]"
            )
    return array


def choice(value, name, options):
    """Return `value` if it is one of `options`, else raise a ValueError listing them."""
    if value not in options:
        listed = ", ".join(repr(option) for option in options)
        raise ValueError(f"unknown {name} {value!r}: expected one of {listed}")
    return value


def _shown(value):
    """`value`'s repr, cut to a length that fits a one-line message."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
