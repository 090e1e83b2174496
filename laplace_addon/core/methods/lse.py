"""Laplacian Surface Editing [Sorkine et al. 2004, §4].

    E(V′) = Σ_i ‖T_i(V′) δ_i − (L̄ V′)_i‖²

with T_i(V′) the similarity of vertex i's 1-ring, linearized so that
T_i(V′) δ_i = (D V′)_i for a sparse D built at bind (similarity.py). In
displacements d = V′ − V (D V = δ) the energy is ‖A d‖², A = L̄ ⊗ I₃ − D,
one 3u × 3u system, factored (``lse_solver="direct"``) or solved by block
conjugate gradients preconditioned by the naive factor for each of x, y and
z (``"iterative"``, conjugate_gradients.py): a bind in half the memory or
less on large meshes, at the cost of a slower ``deform(targets)``.

Then the paper's scale correction: the linearized T_i admit a scale, which
shrinks protrusions under large rotations, so each transformed δ_i is given
back its rest length and V′ re-solved with the naive system (naive.py):
L̄ᵀL̄ d = L̄ᵀ(δ″ − δ).

Inputs: a ``Problem``; ``deform`` takes the (h, 3) handle targets and
returns the (u, 3) displacement of the unknowns.
"""

import numpy as np
import scipy.sparse as sp

from .. import affine
from ..similarity import similarity_operator
from ..systems import IterativeSystem, build_system, interleaved, reduced_columns, soft_terms
from . import naive
from .naive import NaiveSolver, laplacian_rows

# "auto" solves LSE iteratively from this many unknown vertices. Measured (one
# process per variant, 2 shared cores; bind with one group's 12 affine
# responses), iterative against direct: bind time 0.4× and peak memory 0.5× on
# the 20k-vertex tube, 0.35× and 0.47× at 50k, 0.9× and 0.47× on the 134k-vertex
# scan (1.4 GB against 2.9 GB: the direct factor grows faster than the mesh).
# The price is ``deform(targets)`` without precomputed responses: 10–17× a
# back-substitution on the tubes, ~120× on the scan (an irregular mesh, ~500
# iterations). Below 20k the direct bind takes a few seconds and memory is no
# concern, so the faster solves win.
LSE_ITERATIVE_FROM = 20_000
# The iterative LSE solve's relative residual per right-hand side: measured, it
# brings the result to within 2e-10 of the bounding-box diagonal of the direct
# solve up to 20k vertices; at 50k and on the 134k scan the two differ by
# ~1.3e-8 for this or any tighter tolerance, the direct solve's own rounding in
# this ill-conditioned system (1e-10 leaves 1.9e-8 at 50k).
LSE_TOLERANCE = 1e-12
# Measured solves took 30–80 iterations on the tubes, 135 (bind) and ~500 (one
# right-hand side) on the scan; four times that is a failure to converge.
LSE_MAX_ITERATIONS = 2000
# LSE_TOLERANCE sits at the rounding floor, which some meshes do not reach: the
# Botsch–Sorkine plane's solve stagnated at 1.59e-12 and failed after 2000
# iterations and 70 s. A solve that has stagnated below this has converged as
# far as rounding allows; one that stalls above it, or runs out of
# iterations, falls back to the direct solver.
LSE_ATTAINABLE = 1e-9


def response_bytes(problem):
    """Bytes of what bind keeps for the affine maps: the naive responses (scale
    correction) and the transformed coordinates' (rows + u) × 36 per group."""
    columns = 4 * problem.affine_group_count
    size = 9 * (len(problem.unknown) + int(problem.near_unknown.sum())) * columns * 8
    if problem.options.scale_correction:
        size += naive.response_bytes(problem)
    return size


def resolved_solver(problem):
    """The solver ``lse_solver`` means for this many unknowns; see LSE_ITERATIVE_FROM.

    Handles moved as affine groups whose responses would not be kept get the
    direct solver whatever the size: each of their updates is then a solve,
    which must be a back-substitution, not hundreds of CG iterations.
    """
    chosen = problem.options.lse_solver
    if chosen != "auto":
        return chosen
    if len(problem.unknown) < LSE_ITERATIVE_FROM:
        return "direct"
    grouped = problem.affine_groups is not None and len(problem.handles) > 0
    if grouped and not problem.keep_affine_responses:
        return "direct"
    return "iterative"


def per_axis_responses(naive_responses, group_count):
    """The naive responses laid out as LSE's, each axis moving alone: LSE's CG's first guess.

    LSE is the naive system corrected by the similarity terms, so the naive
    response to entry (c, b) of a group's map, on axis c only, starts its CG
    closer than zero does (measured on the tubes: 28 block iterations instead of
    32 at 10k vertices, 34 at 50k).

    Parameters
    ----------
    naive_responses : (u, 4k) float64, column 4g + b (affine.py's scalar layout)
    group_count : int k

    Returns
    -------
    (3u, 12k) float64, row 3i + c and column 12g + 4c + b (affine.py's LSE layout)
    """
    unknowns = naive_responses.shape[0]
    by_entry = naive_responses.reshape(unknowns, group_count, 4)
    guess = np.zeros((unknowns, 3, group_count, 3, 4))
    for axis in range(3):
        guess[:, axis, :, axis, :] = by_entry
    return guess.reshape(3 * unknowns, 12 * group_count)


class LseSolver:
    """LSE's 3u × 3u system, and the naive one of its scale correction.

    With affine responses, ``lse`` with scale correction uses its solution only
    through the transformed coordinates δ + D (V′ − V), so it keeps their
    response (rows × 12 per group) instead of the solution's.
    """

    response_bytes = staticmethod(response_bytes)

    def __init__(self, problem, stats):
        self.problem = problem
        self.stats = stats
        self.iterative = resolved_solver(problem) == "iterative"
        stats.lse_solver = "iterative" if self.iterative else "direct"
        self.naive = NaiveSolver(problem, stats) if problem.options.scale_correction else None
        if self.naive is not None:
            naive_rows = self.naive
            rows, self.rows_operator, deltas = (
                naive_rows.rows,
                naive_rows.rows_operator,
                naive_rows.deltas,
            )
        else:
            rows, self.rows_operator, deltas = laplacian_rows(problem)
        self.rest_deltas = deltas[rows]
        self.similarity_rows = similarity_operator(problem.rest, deltas, problem.edges, rows)
        laplacian_rows_3 = sp.kron(self.rows_operator, sp.identity(3), format="csr")
        rows_operator = laplacian_rows_3 - self.similarity_rows
        if self.iterative:
            self.system = self._iterative_system(rows_operator)
            self._rows_for_fallback = rows_operator
        else:
            # With responses kept, an update is a product with them (with the scale
            # correction, with the turn responses): "few" solves.
            solves = "few" if problem.keep_affine_responses else "many"
            self.system = build_system(
                problem, stats, 3, rows_operator=rows_operator, solves=solves
            )
        self.turn_responses = None
        self.previous = None
        if problem.keep_affine_responses:
            self._precompute_responses()

    def _iterative_system(self, rows_operator):
        """LSE's system for block PCG, preconditioned by the naive factor (built if needed)."""
        problem = self.problem
        if self.naive is not None:
            preconditioner = self.naive.system
        else:  # no scale correction: factored for the preconditioner alone
            preconditioner = build_system(problem, self.stats, 1, rows_operator=self.rows_operator)
        unknown, handles = interleaved(problem.unknown), interleaved(problem.handles)
        unknown_columns, coupling = reduced_columns(unknown, handles, rows_operator)
        penalty = None
        if problem.options.constraints == "soft":
            penalty, coupling = soft_terms(problem, 3)
        return IterativeSystem(
            unknown_columns,
            penalty,
            coupling,
            preconditioner.factorization,
            LSE_TOLERANCE,
            LSE_MAX_ITERATIONS,
            LSE_ATTAINABLE,
        )

    def _fall_back_to_direct(self):
        """Factor LSE's system after the iterative solver failed; later solves back-substitute."""
        self.system = build_system(
            self.problem, self.stats, 3, rows_operator=self._rows_for_fallback
        )
        self.iterative = False
        self._rows_for_fallback = None
        self.previous = None
        self.stats.lse_solver = "direct"

    def _solved(self, solve):
        """`solve()` with the current system, again with the direct one if iterating failed."""
        try:
            return solve()
        except ValueError:
            if not self.iterative:
                raise
            self._fall_back_to_direct()
            return solve()

    def _precompute_responses(self):
        problem, stats = self.problem, self.stats
        count = problem.affine_group_count
        basis = affine.motion_basis(problem.rest[problem.handles], problem.affine_groups, count, 3)
        guess = None
        if self.naive is not None and self.iterative:
            guess = per_axis_responses(self.naive.system.responses, count)
        self._solved(lambda: self.system.precompute_responses(basis, guess))
        if self.iterative:
            stats.bind_cg_iterations = self.system.iterations
        if self.naive is not None:
            similarity = self.similarity_rows.tocsc()
            turn = similarity[:, interleaved(problem.unknown)] @ self.system.responses
            if problem.options.constraints == "hard":  # soft handles are among the unknowns
                turn += (similarity[:, interleaved(problem.handles)] @ basis).toarray()
            self.turn_responses = turn
            self.system.responses = None
        stats.affine_responses += 12 * count

    def deform(self, targets, warm_start=True, interactive=False):
        # Solved exactly either way: an interactive shape would be this one.
        return self._deform(targets, None, warm_start)

    def deform_affine(self, targets, transforms, warm_start=True):
        return self._deform(targets, transforms, warm_start)

    def reset(self):
        self.previous = None

    def _deform(self, targets, transforms, warm_start):
        problem = self.problem
        moved = targets - problem.rest[problem.handles]
        motion = None if transforms is None else affine.motion_coordinates(transforms, 3)
        if self.naive is None:
            lse_motion = None if motion is None else motion[:, None]
            return self._solve_similarities(moved, lse_motion, warm_start).reshape(-1, 3)
        # T_i(V′) δ_i = (D V′)_i and D V = δ, so the transformed coordinates of the
        # solution are δ + D (V′ − V): one product with the operator LSE already built,
        # or with its precomputed response to the handles' maps.
        if motion is not None and self.turn_responses is not None:
            turn = self.turn_responses @ motion
        else:
            change = np.zeros_like(problem.rest)
            change[problem.unknown] = self._solve_similarities(moved, None, warm_start).reshape(
                -1, 3
            )
            if problem.options.constraints == "hard":  # soft handles are among the unknowns
                change[problem.handles] = moved
            turn = self.similarity_rows @ change.ravel()
        rest_deltas = self.rest_deltas
        turned = rest_deltas + turn.reshape(-1, 3)
        turned_length = np.linalg.norm(turned, axis=1)
        scale = np.divide(
            np.linalg.norm(rest_deltas, axis=1),
            turned_length,
            out=np.ones_like(turned_length),
            where=turned_length > 0,
        )
        # Minimizing ‖L̄V′ − δ″‖² in displacements: L̄ᵀL̄ d = L̄ᵀ(δ″ − δ).
        load = (self.rows_operator.T @ (turned * scale[:, None] - rest_deltas))[problem.unknown]
        naive_motion = None if transforms is None else affine.motion_coordinates(transforms, 1)
        return self.naive.system.solve(moved, load, motion=naive_motion)

    def _solve_similarities(self, moved, motion, warm_start):
        """LSE's (3u, 1) displacement; an iterative solve starts from the previous one.

        The previous solution is a guess, not part of the answer: the solve still
        runs to the same relative residual, so a warm start saves iterations
        (a third on a small drag) and changes the result only within it.
        """
        initial = self.previous if warm_start else None
        displacement = self._solved(
            lambda: self.system.solve(moved.reshape(-1, 1), motion=motion, initial=initial)
        )
        if self.iterative:
            self.stats.cg_iterations = self.system.iterations
            if self.system.iterations:
                self.previous = displacement
        return displacement
