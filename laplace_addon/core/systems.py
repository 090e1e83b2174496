"""The reduced linear systems every method solves, factored or iterative.

Each energy here is quadratic in the displacement d = V′ − V and minimized
by the rest shape; eliminating what is known leaves, on the u unknown degrees
of freedom,

    Q_uu d_u = −Q_uh d_h + extra          (hard handles: d_h given)
    Q_uu d_u =  w² S d_h + extra          (soft: the handles are unknowns held by a
                                           penalty w² ‖d_c − (u_c − v_c)‖² in Q_uu)

- ``ReducedSystem``: Q_uu factored once (solvers.py), each solve a
  back-substitution.
- ``IterativeSystem``: Q_uu = A_uᵀA_u never formed, solved by block PCG
  (conjugate_gradients.py), for LSE's large systems.

Both solve for many right-hand sides at once and can precompute their
responses to a basis of handle motions (affine.py).

Inputs of ``build_system``: a ``Problem`` (problem.py), the number of degrees
of freedom per vertex (1: one system shared by x, y, z; 3: interleaved
3i + c), and the energy as a rows operator A ((rows, dofs·n), ‖A d‖²) or a
quadratic form Q ((dofs·n, dofs·n), dᵀQd).
"""

import time

import numpy as np
import scipy.sparse as sp

from .conjugate_gradients import block_pcg
from .solvers import factorize

# The relative accuracy a probe solve must reach at bind (check_probe_solve):
# ε κ below it, κ(Q) below ~1e13. Solutions of singular systems are off by 0.1
# to 1e15 (measured: a bowtie's free wing, 0.1 with SuperLU and 0.87 with
# CHOLMOD); the Botsch–Sorkine cases reach 7e-15 (ARAP) to 2e-8 (LSE on the
# cactus), and larger meshes condition LSE's bi-Laplacian-like system worse.
PROBE_ACCURACY = 1e-3


def interleaved(vertex_indices):
    """Degrees of freedom 3i, 3i+1, 3i+2 of each vertex i, in order."""
    return (3 * vertex_indices[:, None] + np.arange(3)).ravel()


def dofs_of(vertex_indices, dofs_per_vertex):
    """The degrees of freedom of `vertex_indices` for 1 or 3 per vertex."""
    return interleaved(vertex_indices) if dofs_per_vertex == 3 else np.asarray(vertex_indices)


class LinearSystem:
    """What every reduced system does with its ``_solve(rhs, initial)``: the
    solutions for handle displacements, and the precomputed affine responses.

    ``iterations`` counts the iterations of the latest solve (0 for a
    back-substitution).
    """

    handle_coupling = None
    responses = None
    iterations = 0

    def precompute_responses(self, motion_basis, initial=None):
        """Solve once for each column of the (h·dofs, c) handle-displacement basis, as one block.

        `initial`, a (u, c) guess at the responses, is where an iterative solve starts.
        """
        self.responses = self._solve((self.handle_coupling @ motion_basis).toarray(), initial)

    def solve(self, handle_displacement, extra=None, motion=None, initial=None):
        """d_u for the handle displacement, or for its `motion` coordinates when precomputed.

        `initial`, a guess at d_u, is where an iterative solve starts.
        """
        self.iterations = 0
        if motion is not None and self.responses is not None:
            displacement = self.responses @ motion
            if extra is not None:
                displacement += self._solve(extra)
            return displacement
        rhs = self.handle_coupling @ handle_displacement
        if extra is not None:
            rhs = rhs + extra
        return self._solve(rhs, initial)


class ReducedSystem(LinearSystem):
    """A quadratic energy in the displacement d = V' − V, reduced to its unknowns.

        Q_uu d_u = −Q_uh d_h + extra          (hard handles: d_h given)
        Q_uu d_u =  w² S d_h + extra          (soft: handles are unknowns with a
                                               w² penalty already in Q_uu)

    Every energy here is minimized by the rest shape, so in displacements the
    constant terms vanish exactly: an unmoved handle gives d = 0 to the last bit,
    not a rest shape rebuilt through an ill-conditioned solve. A solve is one
    sparse product and one back-substitution.

    Parameters
    ----------
    lower_block : (u, u) sparse, the lower triangle of the SPD Q_uu
    handle_coupling : (u, h) sparse, the map from handle displacements to the load
    backend : one of solvers.BACKENDS
    matrix : the whole (u, u) Q_uu to keep for ``residual`` (ARAP's gradient), or
        None to keep only the factor
    solves : "few" | "many", what dominates the factor's use: how "auto" picks
        the backend (solvers.py)
    """

    def __init__(self, lower_block, handle_coupling, backend, matrix=None, solves="many"):
        start = time.perf_counter()
        self.factorization = factorize(lower_block, backend, solves)
        check_probe_solve(lower_block, self.factorization.solve)
        self.factor_seconds = time.perf_counter() - start
        self.handle_coupling = handle_coupling
        self.matrix = matrix

    def residual(self, displacement, handle_displacement, extra):
        """Q_uu d_u − (load of the handles + extra): half the energy's gradient in d_u."""
        return self.matrix @ displacement - self.handle_coupling @ handle_displacement - extra

    def _solve(self, rhs, initial=None):
        """A back-substitution, which has no use for a guess."""
        return self.factorization.solve(rhs)


class IterativeSystem(LinearSystem):
    """LSE's Q_uu = A_uᵀA_u (+ the soft penalty) solved by block PCG, never formed.

    ``ReducedSystem``'s equations, solved iteratively. Q_uu d is
    applied as A_uᵀ(A_u d): A_u, the unknowns' columns of LSE's rows, has a third
    of Q_uu's entries (1-ring rows against Q's 2-ring ones) and measured as fast
    a product. The preconditioner is the naive system on the same unknowns
    (L̄ᵀL̄ and the same penalty) for each of x, y and z, M = (L̄ᵀL̄)⁻¹ ⊗ I₃: LSE is
    that system corrected by the similarity terms. It is one back-substitution
    of a factor LSE's scale correction needs anyway, and it keeps the count
    nearly independent of the size on regular meshes (one right-hand side:
    65, 69, 72 iterations at 5k, 20k, 50k vertices; the 12 affine responses
    together, from the naive responses: 28 at 10k and 50k); an irregular scan
    needs more (509, and 131 for the responses, at 134k).

    Parameters
    ----------
    unknown_columns : (rows, u) sparse A_u
    penalty : (u,) float64 soft-constraint diagonal w², or None (hard)
    handle_coupling : (u, h) sparse, the map from handle displacements to the load
    preconditioner : the naive system's factorization, solving (u/3, j) blocks
    tolerance : float > 0, the relative residual every right-hand side must reach
    max_iterations : int ≥ 1, block iterations before the solve is a failure
    attainable : optional float, where a stagnated solve counts as converged
        (conjugate_gradients.py)
    """

    def __init__(
        self,
        unknown_columns,
        penalty,
        handle_coupling,
        preconditioner,
        tolerance,
        max_iterations,
        attainable=None,
    ):
        self.unknown_columns = unknown_columns.tocsr()
        self.penalty = None if penalty is None else penalty[:, None]
        self.handle_coupling = handle_coupling
        self.preconditioner = preconditioner
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.attainable = attainable

    def apply(self, displacement):
        """Q_uu d for a (u, j) block.

        A_uᵀ is A_u's CSR read as CSC: measured as fast a product as a CSR copy.
        """
        product = self.unknown_columns.T @ (self.unknown_columns @ displacement)
        if self.penalty is not None:
            product += self.penalty * displacement
        return product

    def precondition(self, residual):
        """((L̄ᵀL̄)⁻¹ ⊗ I₃) r for a (u, j) block.

        Dof 3i + c is axis c of vertex i, so the block read as (u/3, 3j) holds
        one naive right-hand side per (axis, column): one back-substitution.
        """
        size, columns = residual.shape
        vertex_major = np.ascontiguousarray(residual).reshape(size // 3, 3 * columns)
        return self.preconditioner.solve(vertex_major).reshape(size, columns)

    def _solve(self, rhs, initial=None):
        try:
            solution, self.iterations = block_pcg(
                self.apply,
                self.precondition,
                rhs,
                initial,
                tolerance=self.tolerance,
                max_iterations=self.max_iterations,
                attainable=self.attainable,
            )
        except ValueError as error:
            raise ValueError(
                f"lse's iterative solver failed: {error}; lse_solver='direct' factors "
                "the system instead"
            ) from error
        return solution


def check_probe_solve(lower, solve):
    """Raise ValueError unless `solve` recovers a random x from Q x to PROBE_ACCURACY.

    A factorization of a matrix that is singular to working precision can
    complete (SuperLU without pivoting, CHOLMOD on a numerically semidefinite
    matrix) and then return garbage of any size with no error. The relative
    forward error of a probe whose every eigencomponent is O(1) is about ε κ(Q),
    so this bounds the condition number at ~PROBE_ACCURACY / ε: one product and
    one back-substitution at bind, for every backend alike.

    Parameters
    ----------
    lower : (u, u) sparse, the lower triangle of Q
    solve : callable, (u, 1) → (u, 1), Q⁻¹ as factored
    """
    size = lower.shape[0]
    probe = np.random.default_rng(0).standard_normal((size, 1))
    strict = sp.tril(lower, k=-1, format="csr")
    product = lower @ probe + strict.T @ probe
    with np.errstate(all="ignore"):
        error = np.abs(solve(product) - probe).max()
    if not error <= PROBE_ACCURACY * np.abs(probe).max():
        raise ValueError(
            "the system is singular to working precision (a probe solve is off by "
            f"{error:.1e} of 1): look for degenerate parts (a vertex where two fans "
            "meet, triangles of near-zero width) or too weak soft constraints"
        )


def reduced_columns(unknown, handles, rows_operator):
    """A_u, the unknown columns of A, and −Q_uh = −A_uᵀA_h of ‖A d‖²."""
    columns = rows_operator.tocsc()
    unknown_columns = columns[:, unknown]
    return unknown_columns, -(unknown_columns.T @ columns[:, handles]).tocsr()


def reduced_blocks(unknown, handles, rows_operator=None, quadratic=None):
    """Q_uu and −Q_uh of ‖A d‖² (Q = AᵀA, formed on those columns only) or of dᵀQd.

    A function of its own so that the large intermediates are freed on return,
    before the factorization needs the memory.
    """
    if rows_operator is not None:
        unknown_columns, coupling = reduced_columns(unknown, handles, rows_operator)
        return (unknown_columns.T @ unknown_columns).tocsr(), coupling
    unknown_rows = quadratic.tocsr()[unknown]
    return unknown_rows[:, unknown], -unknown_rows[:, handles]


def soft_terms(problem, dofs_per_vertex):
    """The soft constraints' penalty diagonal on the unknowns and their handle coupling.

    Soft handles are unknowns: a penalty w² ‖d_c − (u_c − v_c)‖², not a
    coupling through the energy, ties them to their targets.

    Returns
    -------
    diagonal : (u·dofs,) float64 w² at the penalized unknowns, 0 elsewhere
    coupling : (u·dofs, h·dofs) sparse, w² from each handle dof to its unknown
    """
    weight = problem.options.soft_weight**2
    unknown = dofs_of(problem.unknown, dofs_per_vertex)
    handles = dofs_of(problem.handles, dofs_per_vertex)
    position = np.full(dofs_per_vertex * len(problem.rest), -1, dtype=np.int64)
    position[unknown] = np.arange(len(unknown))
    constrained = np.concatenate([problem.soft_anchors, problem.handles])
    penalized = position[dofs_of(constrained, dofs_per_vertex)]
    diagonal = np.zeros(len(unknown))
    diagonal[penalized] = weight
    coupling = sp.csr_matrix(
        (np.full(len(handles), weight), (position[handles], np.arange(len(handles)))),
        shape=(len(unknown), len(handles)),
    )
    return diagonal, coupling


def build_system(
    problem,
    stats,
    dofs_per_vertex,
    rows_operator=None,
    quadratic=None,
    keep_matrix=False,
    solves="many",
):
    """Reduce, factor and count (in `stats`) an energy over vertex blocks of `dofs_per_vertex`.

    The energy is either ‖A d‖² with `rows_operator` A, whose Q = AᵀA is only
    ever formed on the unknown columns, or dᵀQd with `quadratic` Q. `solves`
    says what dominates the factor's use: "few" for a factor solved at bind
    for its affine responses and on no path that repeats after (a live update
    is then a product with them), "many" otherwise; "auto" picks the backend
    by it, and ``stats.backend`` names every backend the bind used.
    """
    unknown = dofs_of(problem.unknown, dofs_per_vertex)
    handles = dofs_of(problem.handles, dofs_per_vertex)
    block, coupling = reduced_blocks(unknown, handles, rows_operator, quadratic)
    if problem.options.constraints == "soft":
        penalty, coupling = soft_terms(problem, dofs_per_vertex)
        block = block + sp.diags(penalty)
    # Only the lower triangle goes on: unless kept, the full block is freed
    # before factoring.
    lower = sp.tril(block, format="csr")
    kept = block.tocsr() if keep_matrix else None
    del block
    system = ReducedSystem(lower, coupling, problem.backend, kept, solves)
    used = stats.backend.split("+") if stats.factorizations else []
    stats.backend = "+".join(dict.fromkeys([*used, system.factorization.name]))
    stats.factorizations += 1
    stats.factor_seconds += system.factor_seconds
    return system
