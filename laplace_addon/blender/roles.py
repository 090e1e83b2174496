"""Per-vertex role codes, the encoding of the ``.laplace_role`` attribute, and back to index sets.

Imports neither ``bpy`` nor the rest of the Blender layer: the codes are the
Blender layer's file format (``stored``), but turning them into the engine's
anchors, handles and region is plain numpy.

    ROLE_OUTSIDE (-1)      outside the region of interest, never moves
    ROLE_FREE (0)          solved for
    ROLE_ANCHOR (1)        stays at rest
    ROLE_FIRST_HANDLE + k  follows handle k (0-based, in the settings' order)
"""

import dataclasses

import numpy as np

from ..core.symmetry import mirrored_handles

ROLE_OUTSIDE = -1
ROLE_FREE = 0
ROLE_ANCHOR = 1
ROLE_FIRST_HANDLE = 2


def vertex_roles(count, anchors, handle_sets, roi=None):
    """Per-vertex roles from index sets; handle membership wins over anchors.

    Parameters
    ----------
    count : int, number of vertices
    anchors : int indices of the anchor group
    handle_sets : list of int index arrays, one per handle (pairwise disjoint)
    roi : optional int indices of the region of interest

    Returns
    -------
    roles : (count,) int64, see the module docstring
    overlap : int, anchor vertices that are also handle vertices
    """
    roles = np.full(count, ROLE_FREE, dtype=np.int64)
    if roi is not None:
        roles[:] = ROLE_OUTSIDE
        roles[roi] = ROLE_FREE
    roles[anchors] = ROLE_ANCHOR
    in_handle = np.zeros(count, dtype=bool)
    for number, members in enumerate(handle_sets):
        roles[members] = ROLE_FIRST_HANDLE + number
        in_handle[members] = True
    overlap = int(np.count_nonzero(in_handle[np.asarray(anchors, dtype=np.int64)]))
    return roles, overlap


def handle_count(roles):
    """How many handles a (n,) role array numbers (0 when none)."""
    return max(int(roles.max(initial=ROLE_FREE)) - ROLE_FIRST_HANDLE + 1, 0)


@dataclasses.dataclass
class Constraints:
    """The engine's view of a role array."""

    anchors: np.ndarray  # (a,) int64 indices
    handles: np.ndarray  # (h,) int64 indices, grouped by handle
    handle_ids: np.ndarray  # (h,) int64: for each entry of `handles`, the handle it belongs to
    roi: np.ndarray | None  # (r,) int64 indices, or None for the whole mesh


def constraints_from_roles(roles):
    """Split a (n,) role array into anchors, handles (grouped, in handle order) and ROI."""
    handle_vertices = np.flatnonzero(roles >= ROLE_FIRST_HANDLE)
    # A stable sort by handle number keeps each handle's vertices in index order.
    order = np.argsort(roles[handle_vertices], kind="stable")
    handles = handle_vertices[order]
    roi = np.flatnonzero(roles != ROLE_OUTSIDE) if np.any(roles == ROLE_OUTSIDE) else None
    return Constraints(
        anchors=np.flatnonzero(roles == ROLE_ANCHOR),
        handles=handles,
        handle_ids=roles[handles] - ROLE_FIRST_HANDLE,
        roi=roi,
    )


def mirrored_constraints(constraints, mirror, handle_count):
    """`constraints` with each handle's mirror image as a handle of its own.

    Handle k's mirrored vertices (``core.symmetry.mirrored_handles``: those no
    handle holds already) form group ``handle_count + k``, moved by S M_k S.
    They leave the anchors (a handle wins, as for a handle group that overlaps
    the anchors) and join the region of interest, if any.
    """
    extra, extra_groups = mirrored_handles(mirror, constraints.handles, constraints.handle_ids)
    roi = constraints.roi
    return Constraints(
        anchors=np.setdiff1d(constraints.anchors, extra),
        handles=np.concatenate([constraints.handles, extra]),
        handle_ids=np.concatenate([constraints.handle_ids, extra_groups + handle_count]),
        roi=None if roi is None else np.union1d(roi, extra),
    )
