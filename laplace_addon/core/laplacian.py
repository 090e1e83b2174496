"""Graph Laplacians of a triangle mesh: cotangent and uniform weights.

    L = Σ_edges w_ij (e_i − e_j)(e_i − e_j)ᵀ,   (L x)_i = Σ_j w_ij (x_i − x_j)

Sign convention: L is **positive** semidefinite, the negative of libigl's
``cotmatrix``. ``row_normalized(L)`` divides each row by its diagonal, giving the
report's differential coordinates δ_i = v_i − Σ_j w̄_ij v_j with Σ_j w̄_ij = 1
[Sorkine et al. 2004, eq. 1].

Cotangent weights [Pinkall and Polthier 1993; Meyer et al. 2003]:
w_ij = ½ (cot α_ij + cot β_ij), the angles opposite edge ij in its (one, two, or
on a non-manifold edge more) triangles. Each triangle contributes ½ cot of each
corner to the opposite edge, computed intrinsically from edge lengths,
cot θ_k = (l_i² + l_j² − l_k²) / (4 A), with the area A by Kahan's stable Heron.

Degenerate triangles: a triangle whose triangle inequality holds with a margin
below ε (zero area, needle or cap, coincident vertices) has its three edge
lengths increased by the same amount until the margin is ε, the *intrinsic
mollification* of [Sharp and Crane 2020, §4.5] applied per triangle, with
ε = 1e-5 × the mean edge length. Its weights are then finite, and the triangle's
element matrix stays positive semidefinite with the constants as its null space,
so L keeps exactly one null vector per connected component; its negative
(near-180°) cotangent is then dropped, so that the element matrix is a graph
Laplacian. Triangles with a margin of at least ε, all of them on a clean mesh,
are untouched, so L equals ``-igl.cotmatrix`` there to rounding.
"""

import numpy as np
import scipy.sparse as sp

MOLLIFY_FACTOR = 1e-5


def edge_index(triangles):
    """Each triangle's three edges (opposite corners 0, 1, 2) as rows of unique edges.

    Returns
    -------
    edges : (k, 2) int64, each row (i, j) with i < j, sorted, each edge once
    inverse : (3m,) int64, the edge opposite corner c of triangle t at c·m + t
    """
    opposite = np.concatenate([triangles[:, [1, 2]], triangles[:, [2, 0]], triangles[:, [0, 1]]])
    low, high = opposite.min(axis=1), opposite.max(axis=1)
    # One int64 key per edge: a 1-D unique sorts far faster than rows with axis=0.
    stride = np.int64(high.max() + 1) if len(high) else np.int64(1)
    keys, inverse = np.unique(low * stride + high, return_inverse=True)
    return np.stack([keys // stride, keys % stride], axis=1), inverse.ravel()


def unique_edges(triangles):
    """Undirected edges of a triangle list.

    Parameters
    ----------
    triangles : (m, 3) int array

    Returns
    -------
    edges : (k, 2) int64 array, each row (i, j) with i < j, sorted, each edge once
    """
    return edge_index(triangles)[0]


def half_cotangents(vertices, triangles):
    """Half the cotangent of every triangle corner, with per-triangle mollification.

    Parameters
    ----------
    vertices : (n, 3) float64
    triangles : (m, 3) int

    Returns
    -------
    half_cot : (m, 3) float64, ½ cot of the angle at corner k, which weighs the
        opposite edge (triangles[:, k+1], triangles[:, k+2])
    mollified : (m,) bool, the triangles whose lengths were mollified
    """
    corners = vertices[triangles]
    lengths = np.stack(
        [
            np.linalg.norm(corners[:, 1] - corners[:, 2], axis=1),
            np.linalg.norm(corners[:, 2] - corners[:, 0], axis=1),
            np.linalg.norm(corners[:, 0] - corners[:, 1], axis=1),
        ],
        axis=1,
    )
    mean_length = lengths.mean() if lengths.size else 0.0
    epsilon = MOLLIFY_FACTOR * mean_length if mean_length > 0 else MOLLIFY_FACTOR
    margin = lengths.sum(axis=1) - 2.0 * lengths.max(axis=1)
    mollified = margin < epsilon
    # Adding t to all three lengths raises the margin l_i + l_j − l_k by t.
    lengths[mollified] += (epsilon - margin[mollified])[:, None]

    ordered = -np.sort(-lengths, axis=1)
    a, b, c = ordered[:, 0], ordered[:, 1], ordered[:, 2]
    area = 0.25 * np.sqrt(
        np.maximum((a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c)), 0.0)
    )
    squared = lengths**2
    numerators = squared.sum(axis=1, keepdims=True) - 2.0 * squared
    half_cot = numerators / (8.0 * area[:, None])
    # A mollified triangle is still nearly flat: its corner near 180° has a huge
    # negative cotangent. Dropping that makes its element matrix a graph
    # Laplacian, positive semidefinite whatever the others do, and keeps an ARAP
    # cell containing it from preferring a flipped rotation at rest.
    half_cot[mollified] = np.maximum(half_cot[mollified], 0.0)
    return half_cot, mollified


def cotangent_edge_weights(vertices, triangles):
    """Cotangent weights w_ij = ½ (cot α_ij + cot β_ij) on the unique edges.

    Returns
    -------
    edges : (k, 2) int64, i < j
    weights : (k,) float64
    mollified_count : int, triangles whose lengths were mollified
    """
    half_cot, mollified = half_cotangents(vertices, triangles)
    edges, inverse = edge_index(triangles)
    weights = np.bincount(inverse, weights=half_cot.T.ravel(), minlength=len(edges))
    return edges, weights, int(mollified.sum())


def uniform_edge_weights(triangles):
    """Uniform (graph) weights: w_ij = 1 on every unique edge."""
    edges = unique_edges(triangles)
    return edges, np.ones(len(edges)), 0


def laplacian_from_edges(edges, weights, vertex_count):
    """Assemble the (n, n) positive semidefinite Laplacian of weighted edges, as CSR."""
    i, j = edges[:, 0], edges[:, 1]
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([j, i, i, j])
    values = np.concatenate([-weights, -weights, weights, weights])
    return sp.csr_matrix((values, (rows, cols)), shape=(vertex_count, vertex_count))


def cotangent_laplacian(vertices, triangles):
    """The (n, n) cotangent Laplacian, positive semidefinite: equals ``-igl.cotmatrix``.

    Parameters
    ----------
    vertices : (n, 3) float64
    triangles : (m, 3) int

    Returns
    -------
    L : (n, n) scipy.sparse.csr_matrix, float64
    """
    edges, weights, _ = cotangent_edge_weights(vertices, triangles)
    return laplacian_from_edges(edges, weights, len(vertices))


def uniform_laplacian(triangles, vertex_count):
    """The (n, n) uniform graph Laplacian: degree on the diagonal, −1 per edge."""
    edges, weights, _ = uniform_edge_weights(triangles)
    return laplacian_from_edges(edges, weights, vertex_count)


def row_normalized(laplacian):
    """The report's normalized rows, δ_i = v_i − Σ_j (w_ij / Σ_k w_ik) v_j.

    The divisor is positive for every vertex in a triangle, whatever its angles:
    a triangle adds ½ (cot β + cot γ) = ½ sin α / (sin β sin γ) > 0 to the row sum
    of its corner α (mollified triangles included). Rows of loose vertices are
    zero and stay zero.

    Parameters
    ----------
    laplacian : (n, n) sparse, positive semidefinite convention

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix with unit diagonal where the row sum is positive
    """
    diagonal = laplacian.diagonal()
    scale = np.where(diagonal > 0, 1.0 / np.where(diagonal > 0, diagonal, 1.0), 1.0)
    return sp.diags(scale) @ laplacian.tocsr()
