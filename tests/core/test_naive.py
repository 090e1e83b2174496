"""The naive method (methods/naive.py): the report's augmented least squares."""

import numpy as np

from laplace_addon.core import LaplacianDeformer, cotangent_laplacian, row_normalized
from tests.meshes import (
    grid,
)


def test_soft_constraints_solve_the_reports_augmented_system():
    vertices, faces = grid(7, 7, bump=0.2)
    anchors = np.arange(7)
    handles = np.arange(42, 49)
    weight = 3.0
    targets = vertices[handles] + [0.0, 0.2, 0.4]
    deformer = LaplacianDeformer(
        vertices, faces, anchors, handles, method="naive", constraints="soft", soft_weight=weight
    )
    moved = deformer.deform(targets)
    # L̃ = [L̄; w I_C] and the right-hand side (Δ | w U′), solved by dense least squares.
    normalized = row_normalized(cotangent_laplacian(vertices, faces)).toarray()
    constrained = np.concatenate([anchors, handles])
    selector = np.zeros((len(constrained), len(vertices)))
    selector[np.arange(len(constrained)), constrained] = weight
    augmented = np.vstack([normalized, selector])
    rhs = np.vstack([normalized @ vertices, weight * np.vstack([vertices[anchors], targets])])
    expected = np.linalg.lstsq(augmented, rhs, rcond=None)[0]
    assert abs(moved - expected).max() <= 1e-9
    assert deformer.stats.max_residual > 1e-6, "soft constraints are approximate"
