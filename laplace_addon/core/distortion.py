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
from .scatter import scatter_matrix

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
    return Distortion(rest, triangles, kind).of(deformed)


class Distortion:
    """One measure of distortion against a rest mesh, with what depends on the rest built once.

    ``Distortion(rest, triangles, kind).of(deformed)`` is ``vertex_distortion``;
    a deformer measuring every solve keeps one and pays the edges, their rest
    vectors and weights and the scatter pattern at bind, not per solve.

    rest : (n, 3) float64, triangles : (m, 3) int, kind : "stretch" | "arap"
    """

    def __init__(self, rest, triangles, kind="stretch"):
        if kind not in KINDS:
            raise ValueError(f"unknown distortion {kind!r}: expected one of {', '.join(KINDS)}")
        self.rest = np.asarray(rest, dtype=np.float64)
        self.kind = kind
        count = len(self.rest)
        triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        if len(triangles) == 0:
            self.edges = np.empty((0, 2), dtype=np.int64)
        elif kind == "stretch":
            self.edges = unique_edges(triangles)
        else:
            self.edges, weights, _ = cotangent_edge_weights(self.rest, triangles)
            # Each edge serves the cells of both its ends: e_ij from i, e_ji = −e_ij from j.
            self._weights = np.tile(np.maximum(weights, 0.0), 2)
        # Edge k's two ends, each edge counted once per end (rows k and k + edges).
        self._ends = np.concatenate([self.edges[:, 0], self.edges[:, 1]])
        self._scatter = scatter_matrix(self._ends, count)
        rest_edge = self.rest[self.edges[:, 0]] - self.rest[self.edges[:, 1]]
        if kind == "stretch":
            self._rest_length = np.linalg.norm(rest_edge, axis=1)
            degree = np.bincount(self._ends, minlength=count)
            self._per_edge = np.divide(1.0, degree, out=np.zeros(count), where=degree > 0)
        else:
            self._rest_edge = np.concatenate([rest_edge, -rest_edge])
            size = self._scatter @ (self._weights * (self._rest_edge**2).sum(axis=1))
            self._per_size = np.divide(1.0, size, out=np.zeros(count), where=size > 0)

    def of(self, deformed):
        """(n,) float64 ≥ 0: the distortion of (n, 3) `deformed`; 0 at vertices in no triangle."""
        deformed = np.asarray(deformed, dtype=np.float64)
        if deformed.shape != self.rest.shape or deformed.ndim != 2 or deformed.shape[1] != 3:
            raise ValueError(
                f"rest and deformed must both be (n, 3), got {self.rest.shape}, {deformed.shape}"
            )
        if len(self.edges) == 0:
            return np.zeros(len(self.rest))
        edge = deformed[self.edges[:, 0]] - deformed[self.edges[:, 1]]
        if self.kind == "stretch":
            return self._stretch(edge)
        return self._arap(np.concatenate([edge, -edge]))

    def _stretch(self, edge):
        change = np.zeros_like(self._rest_length)
        measured = self._rest_length > 0
        change[measured] = np.abs(
            np.linalg.norm(edge[measured], axis=1) / self._rest_length[measured] - 1.0
        )
        return (self._scatter @ np.concatenate([change, change])) * self._per_edge

    def _arap(self, edge):
        weighted = self._weights[:, None, None] * edge[:, :, None] * self._rest_edge[:, None, :]
        covariance = (self._scatter @ weighted.reshape(-1, 9)).reshape(-1, 3, 3)
        # The exact (SVD) polar factor: robust for flat and degenerate cells, and
        # this runs once per solve, not once per iteration.
        rotations = exact_closest_rotations(covariance)
        turned = np.einsum("eab,eb->ea", rotations[self._ends], self._rest_edge)
        residual = self._scatter @ (self._weights * ((edge - turned) ** 2).sum(axis=1))
        return residual * self._per_size


def summary(values):
    """The mean and the largest value of a per-vertex distortion, as plain floats."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return {"mean": 0.0, "max": 0.0}
    return {"mean": float(values.mean()), "max": float(values.max())}
