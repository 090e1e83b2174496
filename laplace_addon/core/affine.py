"""Affine handle motions as the coordinates of a linear method's solution.

A handle group g moved by the affine map x ↦ A_g x + t_g displaces its vertex x
by (M_g − I) x̃, with M_g = [A_g | t_g] (3 × 4), I = [I₃ | 0] and x̃ = (x, 1):
linear in the 12 entries of P_g = M_g − I. The hard- or soft-constrained
solutions of ``naive`` and of LSE's similarity system are linear in the handle
displacements, so they are linear in the P_g too: one solve per entry at bind
gives the response to it, and any affine motion of the handles is then a
product of those responses with the entries instead of a solve. This is the
precomputed basis of [Botsch and Kobbelt 2004, "An intuitive framework for
real-time freeform modeling", §4], exact rather than approximate here because
it is the same linear map.

Two layouts, after the systems' unknowns:

- one degree of freedom per vertex, shared by x, y and z (``naive``): the
  motion basis E is (h, 4k), column 4g + b holding x̃_v[b] on group g's rows,
  and the motion is the (4k, 3) matrix of the P_gᵀ stacked;
- three interleaved degrees of freedom per vertex (LSE): E is (3h, 12k),
  column 12g + 4c + b holding x̃_v[b] on row 3v + c, and the motion is the
  vector of the P_g's entries in (g, c, b) order.
"""

import numpy as np
import scipy.sparse as sp

# Precomputed affine responses are dense (unknowns × 4 or 12 per group): kept
# only while they fit in this, beyond it ``deform_affine`` solves as ``deform``.
AFFINE_RESPONSE_BYTES = 256 * 2**20


def motion_basis(handle_rest, groups, group_count, dofs_per_vertex):
    """The sparse basis E of handle displacements that affine group motions span.

    Parameters
    ----------
    handle_rest : (h, 3) float64 rest positions of the handle vertices
    groups : (h,) int64 group of each handle vertex, in [0, group_count)
    group_count : int k
    dofs_per_vertex : 1 or 3, see the module docstring

    Returns
    -------
    (h, 4k) or (3h, 12k) CSC float64
    """
    count = len(handle_rest)
    homogeneous = np.hstack([handle_rest, np.ones((count, 1))])  # (h, 4)
    if dofs_per_vertex == 1:
        rows = np.repeat(np.arange(count), 4)
        columns = (4 * groups[:, None] + np.arange(4)).ravel()
        shape = (count, 4 * group_count)
        values = homogeneous.ravel()
    else:
        dof_rows = 3 * np.arange(count)[:, None] + np.arange(3)  # (h, 3)
        rows = np.broadcast_to(dof_rows[:, :, None], (count, 3, 4)).ravel()
        columns = (12 * groups[:, None, None] + 4 * np.arange(3)[:, None] + np.arange(4)).ravel()
        shape = (3 * count, 12 * group_count)
        values = np.broadcast_to(homogeneous[:, None, :], (count, 3, 4)).ravel()
    return sp.csc_matrix((values, (rows, columns)), shape=shape)


def motion_coordinates(transforms, dofs_per_vertex):
    """The coordinates in `motion_basis` of handle groups moved by `transforms`.

    Parameters
    ----------
    transforms : (k, 3, 4) or (k, 4, 4) float64 affine maps acting on column vectors
    dofs_per_vertex : 1 or 3

    Returns
    -------
    (4k, 3) float64 (one dof per vertex) or (12k,) float64 (three)
    """
    motion = np.array(transforms[:, :3, :4], dtype=np.float64)
    motion[:, :, :3] -= np.eye(3)
    if dofs_per_vertex == 1:
        return motion.transpose(0, 2, 1).reshape(-1, 3)
    return motion.ravel()


def apply_affine(matrix, points):
    """`points` mapped by affine `matrix`: A x + t for M = [A | t], on homogeneous columns.

    Parameters
    ----------
    matrix : (3, 4) or (4, 4) float64 one map for every point, or (k, 3|4, 4) one per point
    points : (k, 3) float64

    Returns
    -------
    (k, 3) float64
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    return np.einsum("...ij,...j->...i", matrix[..., :3, :3], points) + matrix[..., :3, 3]


def transformed(points, groups, transforms):
    """Each point moved by its group's affine map: A_g x + t_g, (h, 3) float64."""
    return apply_affine(transforms[groups], points)
