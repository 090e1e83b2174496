"""The deformation engine: numpy and scipy only, never ``bpy``.

from laplace_addon.core import LaplacianDeformer
deformer = LaplacianDeformer(V, F, anchors, handles, method="arap")
V_new = deformer.deform(targets)
"""

from .deformer import DeformerStats, LaplacianDeformer
from .laplacian import (
    cotangent_edge_weights,
    cotangent_laplacian,
    laplacian_from_edges,
    row_normalized,
    uniform_laplacian,
)
from .options import CONSTRAINTS, LSE_SOLVERS, METHODS, WEIGHTS, DeformOptions
from .rotations import closest_rotations
from .solvers import BACKENDS, cholmod_available, factorize, resolve_backend

__all__ = [
    "BACKENDS",
    "CONSTRAINTS",
    "LSE_SOLVERS",
    "METHODS",
    "WEIGHTS",
    "DeformOptions",
    "DeformerStats",
    "LaplacianDeformer",
    "cholmod_available",
    "closest_rotations",
    "cotangent_edge_weights",
    "cotangent_laplacian",
    "factorize",
    "laplacian_from_edges",
    "resolve_backend",
    "row_normalized",
    "uniform_laplacian",
]
