"""Per-vertex distortion of a deformation: where the mesh strains.

Two measures, both dimensionless and zero exactly where the deformation is
locally rigid, so that they mean the same on a mesh of any size:

- ``"stretch"``: the mean edge-length change of the edges at vertex i,

      s_i = (1 / |N(i)|) Σ_{j ∈ N(i)} |ℓ′_ij / ℓ_ij − 1|

  (0.1 reads as "its edges changed length by 10% on average"); a rotation or a
  translation leaves it at zero, a uniform scale by σ makes it |σ − 1|.
- ``"arap"``: the As-Rigid-As-Possible energy of vertex i's cell
  [Sorkine and Alexa 2007, eq. 3] relative to the cell's rest size,

      a_i = min_R Σ_j w_ij ‖e′_ij − R e_ij‖² / Σ_j w_ij ‖e_ij‖²

  with the cotangent weights raised to zero where negative (so a_i ≥ 0, and it
  is 0 exactly for a rigid motion of the cell). It also sees shear and bending
  that keeps edge lengths, which the stretch cannot.

Edges are ℓ_ij = ‖v_i − v_j‖ on the rest mesh; an edge of zero rest length
counts as unchanged for the stretch. Everything is vectorized over edges.
"""

import numpy as np

from .laplacian import cotangent_edge_weights, unique_edges
from .rotations import exact_closest_rotations
from .scatter import scatter_sum

KINDS = ("stretch", "arap")


def vertex_distortion(rest, deformed, triangles, kind="stretch"):
    """Per-vertex distortion of `deformed` against `rest`; see the module docstring.

    Parameters
    ----------
    rest, deformed : (n, 3) float64 vertex positions, before and after
    triangles : (m, 3) int vertex indices
    kind : "stretch" | "arap"

    Returns
    -------
    (n,) float64 ≥ 0; 0 at vertices in no triangle
    """
    if kind not in KINDS:
        raise ValueError(f"unknown distortion {kind!r}: expected one of {', '.join(KINDS)}")
    rest = np.asarray(rest, dtype=np.float64)
    deformed = np.asarray(deformed, dtype=np.float64)
    if rest.shape != deformed.shape or rest.ndim != 2 or rest.shape[1] != 3:
        raise ValueError(
            f"rest and deformed must both be (n, 3), got {rest.shape}, {deformed.shape}"
        )
    count = len(rest)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) == 0:
        return np.zeros(count)
    if kind == "stretch":
        return _stretch(rest, deformed, unique_edges(triangles), count)
    return _arap(rest, deformed, triangles, count)


def summary(values):
    """The mean and the largest value of a per-vertex distortion, as plain floats."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return {"mean": 0.0, "max": 0.0}
    return {"mean": float(values.mean()), "max": float(values.max())}


def _stretch(rest, deformed, edges, count):
    rest_length = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    length = np.linalg.norm(deformed[edges[:, 0]] - deformed[edges[:, 1]], axis=1)
    change = np.zeros_like(rest_length)
    measured = rest_length > 0
    change[measured] = np.abs(length[measured] / rest_length[measured] - 1.0)
    ends = edges.T.ravel()
    total = scatter_sum(ends, np.concatenate([change, change]), count)
    degree = np.bincount(ends, minlength=count)
    return np.divide(total, degree, out=np.zeros(count), where=degree > 0)


def _arap(rest, deformed, triangles, count):
    edges, weights, _ = cotangent_edge_weights(rest, triangles)
    weights = np.maximum(weights, 0.0)
    # Each edge serves the cells of both its ends: e_ij from i, e_ji = −e_ij from j.
    start = np.concatenate([edges[:, 0], edges[:, 1]])
    rest_edge = rest[edges[:, 0]] - rest[edges[:, 1]]
    edge = deformed[edges[:, 0]] - deformed[edges[:, 1]]
    rest_edge = np.concatenate([rest_edge, -rest_edge])
    edge = np.concatenate([edge, -edge])
    weights = np.concatenate([weights, weights])
    covariance = scatter_sum(
        start, weights[:, None, None] * edge[:, :, None] * rest_edge[:, None, :], count
    )
    # The exact (SVD) polar factor: robust for flat and degenerate cells, and
    # this runs once per solve, not once per iteration.
    rotations = exact_closest_rotations(covariance)
    turned = np.einsum("eab,eb->ea", rotations[start], rest_edge)
    residual = scatter_sum(start, weights * ((edge - turned) ** 2).sum(axis=1), count)
    size = scatter_sum(start, weights * (rest_edge**2).sum(axis=1), count)
    return np.divide(residual, size, out=np.zeros(count), where=size > 0)
