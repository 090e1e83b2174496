"""The report's method: the row-normalized Laplacian's normal equations.

    E(V′) = Σ_i ‖(L̄ V′)_i − δ_i‖²,   δ = L̄ V,   L̄ = D⁻¹ L (rows summing to zero)

minimized in displacements d = V′ − V: L̄ᵀL̄ d = 0 with the constraints
eliminated (or penalized), one u × u factor shared by x, y and z. δ keeps its
rest orientation, so the method is not rotation invariant: the report's
limitation, which ``lse`` and ``arap`` address.

Inputs: a ``Problem``; ``deform`` takes the (h, 3) handle targets and
returns the (u, 3) displacement of the unknowns.
"""

import numpy as np

from .. import affine
from ..laplacian import laplacian_from_edges, row_normalized
from ..systems import build_system


def laplacian_rows(problem):
    """The rows of L̄ that can change and the rest coordinates δ.

    Returns
    -------
    rows : (r,) int64, the vertices near the unknowns
    rows_operator : (r, n) sparse L̄ restricted to those rows
    deltas : (n, 3) float64 δ = L̄ V
    """
    laplacian = laplacian_from_edges(problem.edges, problem.edge_weights, len(problem.rest))
    normalized = row_normalized(laplacian)
    rows = np.flatnonzero(problem.near_unknown)
    return rows, normalized[rows], normalized @ problem.rest


def response_bytes(problem):
    """Bytes of the naive responses to the groups' affine maps: u × 4 per group."""
    return 8 * len(problem.unknown) * 4 * problem.affine_group_count


class NaiveSolver:
    """L̄ᵀL̄ factored once; each deform one back-substitution, or none with affine responses.

    ``rows``, ``rows_operator`` and ``deltas`` (see ``laplacian_rows``) and the
    factored ``system`` are what LSE's scale correction reuses.
    """

    response_bytes = staticmethod(response_bytes)

    def __init__(self, problem, stats):
        self.problem = problem
        self.rows, self.rows_operator, self.deltas = laplacian_rows(problem)
        # With its responses kept, naive's updates are products with them: the
        # factor is solved at bind and by deform(targets) only. LSE's scale
        # correction re-solves this system at every update.
        alone = problem.options.method == "naive" and problem.keep_affine_responses
        self.system = build_system(
            problem, stats, 1, rows_operator=self.rows_operator, solves="few" if alone else "many"
        )
        if problem.keep_affine_responses:
            handles = problem.rest[problem.handles]
            groups, count = problem.affine_groups, problem.affine_group_count
            self.system.precompute_responses(affine.motion_basis(handles, groups, count, 1))
            stats.affine_responses += 4 * count

    def deform(self, targets, warm_start=True, interactive=False):
        # Solved exactly either way: an interactive shape would be this one.
        return self.system.solve(targets - self.problem.rest[self.problem.handles])

    def deform_affine(self, targets, transforms, warm_start=True):
        moved = targets - self.problem.rest[self.problem.handles]
        return self.system.solve(moved, motion=affine.motion_coordinates(transforms, 1))

    def reset(self):
        """A back-substitution carries nothing from one deform to the next."""
