"""Problem: what a bind knows before any method builds its systems.

A frozen record of the validated mesh, its constraints and the roles they
give every vertex, built by ``LaplacianDeformer`` and handed to one method's
solver (methods/). Arrays are shared, not copied: nothing may write to them.

Roles: a vertex is an *anchor* (fixed at rest), a *handle* (moved to its
target), *unknown* (solved for) or *fixed* (outside the roi, in a component
without constraints, or in no triangle: it stays at rest and is left out of
every system). With soft constraints the anchors and handles that can move
are unknowns too, held by a penalty.
"""

import dataclasses

import numpy as np

from .options import DeformOptions


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """A bound mesh and its roles.

    Attributes
    ----------
    rest : (n, 3) float64 rest positions in the solvers' frame, (V − o) / s with o
        the bounding box's centre and s its largest side (deformer.py's
        ``_frame``): every length a solver sees is O(1), wherever the mesh sits
    triangles : (m, 3) int64, without triangles that repeat an index
    anchors : (a,) int64 sorted anchor vertices
    handles : (h,) int64 handle vertices, in the order of ``deform``'s targets
    unknown : (u,) int64 sorted vertices solved for
    near_unknown : (n,) bool, the unknowns and their neighbours: the rows and
        cells that can change
    soft_anchors : (s,) int64, the anchors among the unknowns (soft constraints)
    edges : (k, 2) int64 unique edges, edge_weights : (k,) float64 their
        Laplacian weights (``options.weights``)
    diagonal : float > 0, the bounding box's diagonal in that frame (1 to √3)
    affine_groups : (h,) int64 group of each handle, or None
    affine_group_count : int, groups in ``affine_groups`` (0 without)
    keep_affine_responses : whether the solver precomputes its responses to
        the groups' affine maps (given, wanted and within the memory budget)
    options : DeformOptions
    backend : str, the sparse Cholesky backend asked for (solvers.BACKENDS; "auto"
        is resolved per system by systems.build_system)
    """

    rest: np.ndarray
    triangles: np.ndarray
    anchors: np.ndarray
    handles: np.ndarray
    unknown: np.ndarray
    near_unknown: np.ndarray
    soft_anchors: np.ndarray
    edges: np.ndarray
    edge_weights: np.ndarray
    diagonal: float
    affine_groups: np.ndarray | None
    affine_group_count: int
    keep_affine_responses: bool
    options: DeformOptions
    backend: str
