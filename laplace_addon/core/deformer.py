"""LaplacianDeformer: bind once, deform for any handle targets.

Three energies over the deformed positions V' (n, 3), with anchors fixed at
rest and handles at their targets (hard: eliminated exactly; soft: the report's
weighted least squares, a penalty w² ‖v'_c − u_c‖² per constrained vertex):

- ``naive`` — the report's method: E = Σ_i ‖(L̄ V')_i − δ_i‖², δ = L̄ V at rest,
  L̄ the row-normalized Laplacian. Normal equations L̄ᵀL̄ V' = L̄ᵀ δ, one n × n
  factorization shared by x, y and z. Not rotation invariant: δ keeps its rest
  orientation.
- ``lse`` — Laplacian Surface Editing [Sorkine et al. 2004, §4]: δ_i transformed
  by an implicit linearized similarity T_i(V') (similarity.py); one 3n × 3n
  system, factored (``lse_solver="direct"``) or solved by block conjugate
  gradients preconditioned by the naive factor for each of x, y and z
  (``"iterative"``, conjugate_gradients.py), which binds large meshes in half
  the memory or less, at the cost of a slower ``deform(targets)``. Then the
  paper's scale correction: the linearized T_i admit a scale, which shrinks
  protrusions under large rotations, so each transformed δ_i is given back its
  rest length and V' re-solved with the naive system.
- ``arap`` — As-Rigid-As-Possible [Sorkine and Alexa 2007] (arap.py): local
  rotations / global Poisson solve on the factored cotangent Laplacian,
  accelerated by L-BFGS with that factor as its initial inverse Hessian (so
  an unaccelerated step is exactly a local/global iteration) and
  warm-started from the previous result.

What is solved is only the part that can move: vertices outside ``roi``, in a
connected component with no constraint, or in no triangle stay at rest and are
left out of every system, so a local edit on a large mesh costs its region.
Everything that depends on the handle targets is a right-hand side; the
factorizations happen in ``__init__`` and ``stats.factorizations`` counts them.
When the handles move as groups of affine maps (Empties), ``naive`` and
``lse`` need no solve at all after bind: their solutions are linear in the
maps' entries, whose responses bind precomputes (affine.py).
"""

import dataclasses
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from . import affine, validation
from .arap import ArapTerms, rest_stable_weights
from .conjugate_gradients import block_pcg
from .laplacian import (
    cotangent_edge_weights,
    laplacian_from_edges,
    row_normalized,
    uniform_edge_weights,
)
from .rotations import (
    closest_rotations,
    rotation_from_vector,
    to_components,
    vector_from_rotation,
)
from .scatter import scatter_sum
from .similarity import similarity_operator
from .solvers import factorize, resolve_backend

METHODS = ("naive", "lse", "arap")
WEIGHTS = ("cotangent", "uniform")
CONSTRAINTS = ("hard", "soft")
INITIAL_GUESSES = ("harmonic", "rest")
LSE_SOLVERS = ("auto", "direct", "iterative")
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
# Precomputed affine responses are dense (unknowns × 4 or 12 per group): kept
# only while they fit in this, beyond it ``deform_affine`` solves as ``deform``.
AFFINE_RESPONSE_BYTES = 256 * 2**20
# ARAP's line search: Armijo's sufficient-decrease fraction, and the shortest
# step tried before the iteration stops as converged to rounding.
_ARMIJO = 1e-4
_SHORTEST_STEP = 1.0 / 64


@dataclasses.dataclass
class DeformerStats:
    """What a bind and the latest ``deform`` did. Times are in seconds.

    ``lse_solver`` is "direct" or "iterative" for ``lse`` (empty otherwise);
    ``bind_cg_iterations`` and ``cg_iterations`` are the conjugate-gradient
    iterations of the iterative solver's bind (its affine responses) and of the
    latest ``deform`` (0 when it needed no solve).
    """

    method: str
    weights: str
    constraints: str
    backend: str
    vertices: int
    triangles: int
    lse_solver: str = ""
    unknowns: int = 0
    factorizations: int = 0
    bind_seconds: float = 0.0
    factor_seconds: float = 0.0
    solve_seconds: float = 0.0
    deform_calls: int = 0
    iterations: int = 0
    energy: float = 0.0
    energy_history: list = dataclasses.field(default_factory=list)
    max_residual: float = 0.0
    loose_vertices: int = 0
    unconstrained_components: int = 0
    unconstrained_vertices: int = 0
    mollified_triangles: int = 0
    dropped_triangles: int = 0
    clamped_weights: int = 0
    affine_responses: int = 0
    bind_cg_iterations: int = 0
    cg_iterations: int = 0

    def as_dict(self):
        return dataclasses.asdict(self)


class _LinearSystem:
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


class _ReducedSystem(_LinearSystem):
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
    matrix : the whole (u, u) Q_uu to keep for ``residual`` (ARAP's gradient), or
        None to keep only the factor
    """

    def __init__(self, lower_block, handle_coupling, backend, matrix=None):
        start = time.perf_counter()
        self.factorization = factorize(lower_block, backend)
        self.factor_seconds = time.perf_counter() - start
        self.handle_coupling = handle_coupling
        self.matrix = matrix

    def residual(self, displacement, handle_displacement, extra):
        """Q_uu d_u − (load of the handles + extra): half the energy's gradient in d_u."""
        return self.matrix @ displacement - self.handle_coupling @ handle_displacement - extra

    def _solve(self, rhs, initial=None):
        """A back-substitution, which has no use for a guess."""
        return self.factorization.solve(rhs)


class _IterativeSystem(_LinearSystem):
    """LSE's Q_uu = A_uᵀA_u (+ the soft penalty) solved by block PCG, never formed.

    ``_ReducedSystem``'s equations, solved iteratively. Q_uu d is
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
    """

    def __init__(self, unknown_columns, penalty, handle_coupling, preconditioner):
        self.unknown_columns = unknown_columns.tocsr()
        self.penalty = None if penalty is None else penalty[:, None]
        self.handle_coupling = handle_coupling
        self.preconditioner = preconditioner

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
                tolerance=LSE_TOLERANCE,
                max_iterations=LSE_MAX_ITERATIONS,
            )
        except ValueError as error:
            raise ValueError(
                f"lse's iterative solver failed: {error}; lse_solver='direct' factors "
                "the system instead"
            ) from error
        return solution


def _reduced_columns(unknown, handles, rows_operator):
    """A_u, the unknown columns of A, and −Q_uh = −A_uᵀA_h of ‖A d‖²."""
    columns = rows_operator.tocsc()
    unknown_columns = columns[:, unknown]
    return unknown_columns, -(unknown_columns.T @ columns[:, handles]).tocsr()


def _reduced_blocks(unknown, handles, rows_operator=None, quadratic=None):
    """Q_uu and −Q_uh of ‖A d‖² (Q = AᵀA, formed on those columns only) or of dᵀQd.

    A function of its own so that the large intermediates are freed on return,
    before the factorization needs the memory.
    """
    if rows_operator is not None:
        unknown_columns, coupling = _reduced_columns(unknown, handles, rows_operator)
        return (unknown_columns.T @ unknown_columns).tocsr(), coupling
    unknown_rows = quadratic.tocsr()[unknown]
    return unknown_rows[:, unknown], -unknown_rows[:, handles]


def _per_axis_responses(naive_responses, group_count):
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


def _connected_groups(members, edges, vertex_count):
    """Label each vertex of `members` by its connected part of the subgraph they induce."""
    inside = np.zeros(vertex_count, dtype=bool)
    inside[members] = True
    kept = edges[inside[edges[:, 0]] & inside[edges[:, 1]]]
    graph = sp.csr_matrix(
        (np.ones(len(kept)), (kept[:, 0], kept[:, 1])), (vertex_count, vertex_count)
    )
    _, labels = connected_components(graph, directed=False)
    _, groups = np.unique(labels[members], return_inverse=True)
    return groups


class _Lbfgs:
    """L-BFGS directions [Nocedal 1980] with the factored system as initial inverse Hessian.

    For fixed rotations the ARAP energy is quadratic in the unknowns with
    Hessian 2Q, so the initial direction −Q⁻¹ r (r = ½∇E) is exactly the
    local/global step [Liu, Bouaziz and Kavan 2017]; the last `memory` pairs of
    steps s and gradient changes y correct it for how the rotations move with
    the positions. Pairs without positive curvature are skipped, which keeps
    every direction a descent direction.
    """

    def __init__(self, memory, inverse):
        self.memory = memory
        self.inverse = inverse
        self.pairs = []

    def direction(self, gradient):
        q = gradient.copy()
        alphas = []
        for step, change, rho in reversed(self.pairs):
            alphas.append(rho * np.vdot(step, q))
            q -= alphas[-1] * change
        direction = self.inverse(q)
        for (step, change, rho), alpha in zip(self.pairs, reversed(alphas), strict=True):
            direction += (alpha - rho * np.vdot(change, direction)) * step
        return -direction

    def update(self, step, change):
        curvature = np.vdot(step, change)
        if self.memory and curvature > 1e-10 * np.linalg.norm(step) * np.linalg.norm(change):
            self.pairs.append((step, change, 1.0 / curvature))
            del self.pairs[: -self.memory]


def _interleaved(vertex_indices):
    """Degrees of freedom 3i, 3i+1, 3i+2 of each vertex i, in order."""
    return (3 * vertex_indices[:, None] + np.arange(3)).ravel()


class LaplacianDeformer:
    """Detail-preserving deformation of a triangle mesh; see the module docstring.

    Parameters
    ----------
    vertices : (n, 3) float64 rest positions
    triangles : (m, 3) int vertex indices (triangles repeating an index are dropped)
    anchors : int indices that stay at rest
    handles : int indices (distinct) whose targets ``deform`` takes, in this order
    method : "naive" | "lse" | "arap"
    weights : "cotangent" | "uniform"
    roi : optional int indices, the only vertices allowed to move (handles always may)
    constraints : "hard" (exact) | "soft" (penalty with `soft_weight`)
    soft_weight : float > 0, the weight w of the report's augmented rows
    backend : "auto" | "cholmod" | "superlu"
    max_iterations : int ≥ 1, ARAP local/global iterations per ``deform``
    tolerance : float ≥ 0, ARAP stops once the relative energy decrease is below it
    scale_correction : bool, ``lse`` only: restore each δ_i's rest length
    initial_guess : ``arap`` only, where a deform without a warm start begins:
        "harmonic" (each handle group's best-fit rotation, interpolated over the
        mesh as rotation vectors by the factored Laplacian, then one global
        step: rotation-aware at the cost of one extra solve) or "rest" (the rest
        shape with the handles moved, as libigl and CGAL start)
    lbfgs_memory : ``arap`` only, L-BFGS acceleration of the local/global
        iteration with this many past steps; 0 runs plain local/global iterations
    keep_negative_weights : ``arap`` with cotangent weights only. False (the
        default) raises every negative weight (an obtuse angle's) to zero, so
        that E ≥ 0 with the rest shape its minimum: with negative weights E
        can fall below zero, the rest shape is a saddle, and a small handle
        motion lets the mesh slide away from it (measured, a move of 0.1% of
        the diagonal moves the Stanford bunny 3.6× and the camel head 14× as
        far within 10 iterations, to negative energies). True keeps them as
        libigl does, except where they make a rest cell indefinite (arap.py):
        the same energy as libigl's, for comparing with it
    affine_groups : optional (len(handles),) int ≥ 0, the group of each handle
        vertex when the handles move as groups of affine maps (``deform_affine``);
        ``naive`` and ``lse`` then precompute their responses to those maps
    lse_solver : ``lse`` only, how its 3n × 3n system is solved: "direct" (a
        Cholesky factor of it with `backend`: each solve a back-substitution,
        but the factor of this bi-Laplacian-like system takes minutes and
        gigabytes on 100k-vertex meshes), "iterative" (block conjugate
        gradients preconditioned by the naive factor, to a relative residual
        of 1e-12: a bind in half the memory or less, faster up to ~100k
        vertices; the affine responses are solved together at bind, so
        ``deform_affine`` costs the same, but each ``deform(targets)`` is an
        iterative solve, warm-started from the previous one, 10–100× a
        back-substitution) or "auto" (iterative from 20,000 unknown vertices,
        unless `affine_groups` are given and their responses would not be kept)

    Raises
    ------
    ValueError on malformed input, no constraints, an anchor that is also a
    handle, or (``lse``) a movable part held by collinear constraints only.
    """

    def __init__(
        self,
        vertices,
        triangles,
        anchors,
        handles,
        method="arap",
        weights="cotangent",
        roi=None,
        constraints="hard",
        soft_weight=1.0,
        backend="auto",
        max_iterations=10,
        tolerance=1e-4,
        scale_correction=True,
        initial_guess="harmonic",
        lbfgs_memory=5,
        affine_groups=None,
        lse_solver="auto",
        keep_negative_weights=False,
    ):
        start = time.perf_counter()
        self.rest = validation.as_vertices(vertices)
        count = len(self.rest)
        all_triangles = validation.as_triangles(triangles, count)
        repeated = (
            (all_triangles[:, 0] == all_triangles[:, 1])
            | (all_triangles[:, 1] == all_triangles[:, 2])
            | (all_triangles[:, 2] == all_triangles[:, 0])
        )
        self.triangles = all_triangles[~repeated]
        self.anchors = validation.as_indices(anchors, count, "anchors")
        self.handles = validation.as_indices(handles, count, "handles", unique=True)
        if len(self.anchors) == 0 and len(self.handles) == 0:
            raise ValueError("no constraints: give at least one anchor or handle vertex")
        both = np.intersect1d(self.anchors, self.handles)
        if len(both):
            raise ValueError(
                f"{len(both)} vertex/vertices are both anchor and handle (first: {int(both[0])})"
            )
        self.method = validation.choice(method, "method", METHODS)
        self.weights = validation.choice(weights, "weights", WEIGHTS)
        self.constraints = validation.choice(constraints, "constraints", CONSTRAINTS)
        soft_weight = float(soft_weight)
        if not np.isfinite(soft_weight) or soft_weight <= 0:
            raise ValueError(f"soft_weight must be a positive number, got {soft_weight}")
        self.soft_weight = soft_weight
        if int(max_iterations) != max_iterations or max_iterations < 1:
            raise ValueError(f"max_iterations must be a whole number ≥ 1, got {max_iterations}")
        self.max_iterations = int(max_iterations)
        tolerance = float(tolerance)
        if not np.isfinite(tolerance) or tolerance < 0:
            raise ValueError(f"tolerance must be ≥ 0, got {tolerance}")
        self.tolerance = tolerance
        self.scale_correction = bool(scale_correction)
        self.initial_guess = validation.choice(initial_guess, "initial_guess", INITIAL_GUESSES)
        if int(lbfgs_memory) != lbfgs_memory or lbfgs_memory < 0:
            raise ValueError(f"lbfgs_memory must be a whole number ≥ 0, got {lbfgs_memory}")
        self.lbfgs_memory = int(lbfgs_memory)
        self.keep_negative_weights = bool(keep_negative_weights)
        self.backend = resolve_backend(backend)
        self.lse_solver = validation.choice(lse_solver, "lse_solver", LSE_SOLVERS)

        self.stats = DeformerStats(
            method=self.method,
            weights=self.weights,
            constraints=self.constraints,
            backend=self.backend,
            vertices=count,
            triangles=len(self.triangles),
            dropped_triangles=int(repeated.sum()),
        )
        lower, upper = self.rest.min(axis=0), self.rest.max(axis=0)
        self.diagonal = float(np.linalg.norm(upper - lower)) or 1.0

        if self.weights == "cotangent":
            edges, edge_weights, mollified = cotangent_edge_weights(self.rest, self.triangles)
        else:
            edges, edge_weights, mollified = uniform_edge_weights(self.triangles)
        self.stats.mollified_triangles = mollified
        self.edges, self.edge_weights = edges, edge_weights
        self._adjacency = sp.csr_matrix(
            (np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())), shape=(count, count)
        )

        self._assign_roles(roi)
        self._set_affine_groups(affine_groups)
        if self.method == "lse":
            self.stats.lse_solver = self._resolved_lse_solver()
        self._previous = None
        self._turn_responses = None
        if len(self.unknown):
            self._bind_systems()
            self._bind_affine_responses()
        self.stats.bind_seconds = time.perf_counter() - start

    # Roles -----------------------------------------------------------------

    def _assign_roles(self, roi):
        count = len(self.rest)
        anchor = np.zeros(count, dtype=bool)
        anchor[self.anchors] = True
        handle = np.zeros(count, dtype=bool)
        handle[self.handles] = True
        if roi is None:
            movable = np.ones(count, dtype=bool)
        else:
            movable = np.zeros(count, dtype=bool)
            movable[validation.as_indices(roi, count, "roi")] = True
            movable |= handle
        in_triangle = np.bincount(self.triangles.ravel(), minlength=count) > 0

        pinned = anchor | handle | ~movable
        component_count, labels = connected_components(self._adjacency, directed=False)
        component_pinned = np.bincount(labels, weights=pinned, minlength=component_count) > 0
        floating = in_triangle & ~component_pinned[labels]
        self.stats.loose_vertices = int((~in_triangle).sum())
        self.stats.unconstrained_vertices = int(floating.sum())
        self.stats.unconstrained_components = len(np.unique(labels[floating]))

        unknown = movable & in_triangle & ~floating
        if self.constraints == "hard":
            unknown &= ~(anchor | handle)
        self.unknown = np.flatnonzero(unknown)
        # The rows and cells that can change: the unknowns and their neighbours.
        self._near_unknown = unknown | (self._adjacency @ unknown.astype(float) > 0)
        self._soft_anchors = self.anchors[unknown[self.anchors]]
        self.stats.unknowns = len(self.unknown)
        if self.method == "lse" and len(self.unknown):
            self._check_lse_pinning(labels, component_count, pinned)

    def _resolved_lse_solver(self):
        """The solver ``lse_solver`` means for this many unknowns; see LSE_ITERATIVE_FROM.

        Handles moved as affine groups whose responses would not be kept get the
        direct solver whatever the size: each of their updates is then a solve,
        which must be a back-substitution, not hundreds of CG iterations.
        """
        if self.lse_solver != "auto":
            return self.lse_solver
        if len(self.unknown) < LSE_ITERATIVE_FROM:
            return "direct"
        if self._affine_responses_wanted() and not self._affine_responses_fit():
            return "direct"
        return "iterative"

    def _check_lse_pinning(self, labels, component_count, pinned):
        """LSE leaves a similarity free unless 3 non-collinear constraints hold each part."""
        parts = np.unique(labels[self.unknown])
        members = np.flatnonzero(pinned & np.isin(labels, parts))
        points = (self.rest[members] - self.rest.mean(axis=0)) / self.diagonal
        group = labels[members]
        sums = scatter_sum(group, points, component_count)[parts]
        outer = scatter_sum(group, points[:, :, None] * points[:, None, :], component_count)[parts]
        counts = np.bincount(group, minlength=component_count)[parts][:, None, None]
        mean = sums[:, :, None] / counts
        covariance = outer / counts - mean * np.swapaxes(mean, 1, 2)
        spread = np.linalg.eigvalsh(covariance)[:, 1]
        collinear = int((spread <= 1e-14).sum())
        if collinear:
            raise ValueError(
                "method 'lse' needs at least three non-collinear anchor or handle vertices "
                f"in each movable part; {collinear} part(s) have fewer "
                "(add anchors, or use 'arap' or 'naive')"
            )

    def _set_affine_groups(self, affine_groups):
        if affine_groups is None:
            self.affine_groups, self.affine_group_count = None, 0
            return
        groups = np.asarray(affine_groups)
        if groups.shape != (len(self.handles),) or (
            len(groups) and not np.issubdtype(groups.dtype, np.integer)
        ):
            raise ValueError(
                f"affine_groups must be {len(self.handles)} integer group numbers, one per "
                f"handle vertex, got shape {groups.shape} and dtype {groups.dtype}"
            )
        groups = groups.astype(np.int64)
        if len(groups) and groups.min() < 0:
            raise ValueError(f"affine_groups must be ≥ 0, got {int(groups.min())}")
        self.affine_groups = groups
        self.affine_group_count = int(groups.max()) + 1 if len(groups) else 0

    # Systems ---------------------------------------------------------------

    def _soft_terms(self, dofs_per_vertex):
        """The soft constraints' penalty diagonal on the unknowns and their handle coupling.

        Soft handles are unknowns: a penalty w² ‖d_c − (u_c − v_c)‖², not a
        coupling through the energy, ties them to their targets.
        """
        dofs = _interleaved if dofs_per_vertex == 3 else np.asarray
        unknown, handles = dofs(self.unknown), dofs(self.handles)
        position = np.full(dofs_per_vertex * len(self.rest), -1, dtype=np.int64)
        position[unknown] = np.arange(len(unknown))
        penalized = position[dofs(np.concatenate([self._soft_anchors, self.handles]))]
        diagonal = np.zeros(len(unknown))
        diagonal[penalized] = self.soft_weight**2
        coupling = sp.csr_matrix(
            (
                np.full(len(handles), self.soft_weight**2),
                (position[handles], np.arange(len(handles))),
            ),
            shape=(len(unknown), len(handles)),
        )
        return diagonal, coupling

    def _system(self, dofs_per_vertex, rows_operator=None, quadratic=None, keep_matrix=False):
        """Reduce, factor and count an energy over vertex blocks of `dofs_per_vertex`.

        The energy is either ‖A d‖² with `rows_operator` A, whose Q = AᵀA is only
        ever formed on the unknown columns, or dᵀQd with `quadratic` Q.
        """
        dofs = _interleaved if dofs_per_vertex == 3 else np.asarray
        unknown, handles = dofs(self.unknown), dofs(self.handles)
        block, coupling = _reduced_blocks(unknown, handles, rows_operator, quadratic)
        if self.constraints == "soft":
            penalty, coupling = self._soft_terms(dofs_per_vertex)
            block = block + sp.diags(penalty)
        # Only the lower triangle goes on: unless kept, the full block is freed
        # before factoring.
        lower = sp.tril(block, format="csr")
        kept = block.tocsr() if keep_matrix else None
        del block
        system = _ReducedSystem(lower, coupling, self.backend, kept)
        self.stats.factorizations += 1
        self.stats.factor_seconds += system.factor_seconds
        return system

    def _bind_systems(self):
        near_unknown = self._near_unknown
        self._rows = np.flatnonzero(near_unknown)
        if self.method in ("naive", "lse"):
            laplacian = laplacian_from_edges(self.edges, self.edge_weights, len(self.rest))
            normalized = row_normalized(laplacian)
            self._rows_operator = normalized[self._rows]
            self._deltas = normalized @ self.rest
        if self.method == "naive" or (self.method == "lse" and self.scale_correction):
            self._naive = self._system(1, rows_operator=self._rows_operator)
        else:
            self._naive = None
        if self.method == "lse":
            self._similarity_rows = similarity_operator(
                self.rest, self._deltas, self.edges, self._rows
            )
            laplacian_rows = sp.kron(self._rows_operator, sp.identity(3), format="csr")
            rows_operator = laplacian_rows - self._similarity_rows
            if self.stats.lse_solver == "iterative":
                self._lse = self._iterative_lse_system(rows_operator)
            else:
                self._lse = self._system(3, rows_operator=rows_operator)
        elif self.method == "arap":
            weights = self.edge_weights
            if self.weights == "cotangent" and self.keep_negative_weights:
                weights = rest_stable_weights(self.rest, self.edges, weights)
            elif self.weights == "cotangent":
                weights = np.maximum(weights, 0.0)
            self.stats.clamped_weights = int((weights != self.edge_weights).sum())
            laplacian = laplacian_from_edges(self.edges, weights, len(self.rest))
            self._arap_terms = ArapTerms(self.rest, self.edges, weights, near_unknown, self.unknown)
            self._rest_load = (laplacian @ self.rest)[self.unknown]
            self._arap = self._system(1, quadratic=laplacian, keep_matrix=True)
            self._arap_rest = self.rest[self.unknown]
            self._handle_groups = _connected_groups(self.handles, self.edges, len(self.rest))

    def _iterative_lse_system(self, rows_operator):
        """LSE's system for block PCG, preconditioned by the naive factor (built if needed)."""
        naive = self._naive
        if naive is None:  # no scale correction: factored for the preconditioner alone
            naive = self._system(1, rows_operator=self._rows_operator)
        unknown, handles = _interleaved(self.unknown), _interleaved(self.handles)
        unknown_columns, coupling = _reduced_columns(unknown, handles, rows_operator)
        penalty = None
        if self.constraints == "soft":
            penalty, coupling = self._soft_terms(3)
        return _IterativeSystem(unknown_columns, penalty, coupling, naive.factorization)

    def _affine_responses_wanted(self):
        """Whether bind precomputes affine responses (when they fit)."""
        return self.affine_groups is not None and self.method != "arap" and len(self.handles) > 0

    def _affine_responses_fit(self):
        """Whether the responses ``_bind_affine_responses`` keeps fit AFFINE_RESPONSE_BYTES."""
        columns = 4 * self.affine_group_count
        naive = self.method == "naive" or self.scale_correction
        size = len(self.unknown) * columns if naive else 0
        if self.method == "lse":
            rows = int(self._near_unknown.sum())
            size += 9 * (len(self.unknown) + rows) * columns
        return 8 * size <= AFFINE_RESPONSE_BYTES

    def _bind_affine_responses(self):
        """Responses of the linear systems to every entry of the groups' maps.

        ``lse`` with scale correction uses its solution only through the
        transformed coordinates δ + D (V' − V), so it keeps their response
        (rows × 12 per group) instead of the solution's.
        """
        if not self._affine_responses_wanted() or not self._affine_responses_fit():
            return
        columns = 4 * self.affine_group_count
        rest = self.rest[self.handles]
        groups, count = self.affine_groups, self.affine_group_count
        if self._naive is not None:
            self._naive.precompute_responses(affine.motion_basis(rest, groups, count, 1))
            self.stats.affine_responses += columns
        if self.method == "lse":
            basis = affine.motion_basis(rest, groups, count, 3)
            guess = None
            if self._naive is not None and self.stats.lse_solver == "iterative":
                guess = _per_axis_responses(self._naive.responses, count)
            self._lse.precompute_responses(basis, guess)
            if self.stats.lse_solver == "iterative":
                self.stats.bind_cg_iterations = self._lse.iterations
            if self._naive is not None:
                similarity = self._similarity_rows.tocsc()
                turn = similarity[:, _interleaved(self.unknown)] @ self._lse.responses
                if self.constraints == "hard":  # soft handles are among the unknowns
                    turn += (similarity[:, _interleaved(self.handles)] @ basis).toarray()
                self._turn_responses = turn
                self._lse.responses = None
            self.stats.affine_responses += 3 * columns

    # Deformation -----------------------------------------------------------

    def deform_affine(self, transforms, warm_start=True):
        """Deformed positions with each handle group moved by its affine map.

        The same as ``deform`` of the transformed handle rest positions; for
        ``naive`` and ``lse`` a product with the responses bind precomputed.

        Parameters
        ----------
        transforms : (k, 4, 4) or (k, 3, 4) float64, one affine map per group of
            ``affine_groups`` (acting on column vectors; a bottom row is ignored)
        warm_start : as for ``deform``

        Returns
        -------
        (n, 3) float64 positions (a new array)
        """
        if self.affine_groups is None:
            raise ValueError("deform_affine needs the affine_groups given at bind")
        transforms = validation.as_transforms(transforms, self.affine_group_count)
        targets = affine.transformed(self.rest[self.handles], self.affine_groups, transforms)
        return self._deform(targets, warm_start, transforms)

    def deform(self, handle_targets, warm_start=True):
        """Deformed positions for the handle targets.

        Parameters
        ----------
        handle_targets : (len(handles), 3) float64, in the order of ``handles``
        warm_start : ``arap`` and the iterative ``lse``; False starts from the rest
            shape instead of the previous result, for reproducible one-shot
            deformations (``lse`` differs only within its solver's tolerance)

        Returns
        -------
        (n, 3) float64 positions (a new array)
        """
        targets = validation.as_targets(handle_targets, len(self.handles))
        return self._deform(targets, warm_start)

    def _deform(self, targets, warm_start, transforms=None):
        start = time.perf_counter()
        positions = self.rest.copy()
        positions[self.handles] = targets
        self.stats.iterations = 0
        self.stats.cg_iterations = 0
        self.stats.energy_history = []
        moved = targets - self.rest[self.handles]
        if not moved.any():
            # With the handles at rest the rest shape is every method's solution (for
            # ARAP the minimum its clamped weights, or the fixed point its rest-stable
            # ones, make it): return it exactly, not an iterate converging to it from
            # where the last drag left.
            self._previous = None
            self.stats.energy = 0.0
        elif len(self.unknown) and self.method == "arap":
            self._solve_arap(positions, targets, moved, warm_start)
        elif len(self.unknown):
            if self.method == "naive":
                motion = None if transforms is None else affine.motion_coordinates(transforms, 1)
                displacement = self._naive.solve(moved, motion=motion)
            else:
                displacement = self._solve_lse(moved, transforms, warm_start)
            positions[self.unknown] = self.rest[self.unknown] + displacement
        self.stats.deform_calls += 1
        self.stats.solve_seconds = time.perf_counter() - start
        self.stats.max_residual = self.residual(positions, targets)
        return positions

    def residual(self, positions, handle_targets):
        """Largest distance of an anchor from rest or a handle from its target."""
        errors = [np.linalg.norm(positions[self.handles] - handle_targets, axis=1)]
        errors.append(np.linalg.norm(positions[self.anchors] - self.rest[self.anchors], axis=1))
        return float(max((e.max() for e in errors if len(e)), default=0.0))

    def _solve_lse(self, moved, transforms, warm_start):
        motion = None if transforms is None else affine.motion_coordinates(transforms, 3)
        if self._naive is None:
            lse_motion = None if motion is None else motion[:, None]
            return self._solve_similarities(moved, lse_motion, warm_start).reshape(-1, 3)
        # T_i(V') δ_i = (D V')_i and D V = δ, so the transformed coordinates of the
        # solution are δ + D (V' − V): one product with the operator LSE already built,
        # or with its precomputed response to the handles' maps.
        rest_deltas = self._deltas[self._rows]
        if motion is not None and self._turn_responses is not None:
            turn = self._turn_responses @ motion
        else:
            change = np.zeros_like(self.rest)
            change[self.unknown] = self._solve_similarities(moved, None, warm_start).reshape(-1, 3)
            if self.constraints == "hard":  # soft handles are among the unknowns
                change[self.handles] = moved
            turn = self._similarity_rows @ change.ravel()
        turned = rest_deltas + turn.reshape(-1, 3)
        turned_length = np.linalg.norm(turned, axis=1)
        scale = np.divide(
            np.linalg.norm(rest_deltas, axis=1),
            turned_length,
            out=np.ones_like(turned_length),
            where=turned_length > 0,
        )
        # Minimizing ‖L̄V' − δ''‖² in displacements: L̄ᵀL̄ d = L̄ᵀ(δ'' − δ).
        load = (self._rows_operator.T @ (turned * scale[:, None] - rest_deltas))[self.unknown]
        naive_motion = None if transforms is None else affine.motion_coordinates(transforms, 1)
        return self._naive.solve(moved, load, motion=naive_motion)

    def _solve_similarities(self, moved, motion, warm_start):
        """LSE's (3u, 1) displacement; an iterative solve starts from the previous one.

        The previous solution is a guess, not part of the answer: the solve still
        runs to the same relative residual, so a warm start saves iterations
        (a third on a small drag) and changes the result only within it.
        """
        initial = self._previous if warm_start else None
        displacement = self._lse.solve(moved.reshape(-1, 1), motion=motion, initial=initial)
        if self.stats.lse_solver == "iterative":
            self.stats.cg_iterations = self._lse.iterations
            if self._lse.iterations:
                self._previous = displacement
        return displacement

    def _solve_arap(self, positions, targets, moved, warm_start):
        """Iterate from the warm start or the first guess; the result is left in `positions`."""
        terms, unknown, system = self._arap_terms, self.unknown, self._arap
        rest = self._arap_rest

        def extra(loads):
            return terms.right_hand_side(loads) - self._rest_load

        def local_step(displacement, previous):
            """E(V') = min_R E(V', R) at the displacement d, and its rotations."""
            positions[unknown] = rest + displacement
            rotations, energy = terms.local_step(positions, previous)
            return rotations, energy + self._soft_penalty_energy(positions, targets)

        loads = None
        if warm_start and self._previous is not None:
            # The previous rotations are the local step of the previous positions;
            # only the cells at the moved handles are off, and the first step
            # starts from them as it would from fresh ones, one local step cheaper.
            # Their loads give both the energy here and the first gradient.
            displacement, rotations = self._previous
            positions[unknown] = rest + displacement
            loads = terms.loads(rotations)
            energy = terms.energy(positions, loads) + self._soft_penalty_energy(positions, targets)
        else:
            rotations = None
            displacement = np.zeros_like(rest)
            if self.initial_guess == "harmonic":
                rotations = self._harmonic_rotations(targets)
                displacement = system.solve(moved, extra(terms.loads(rotations)))
            rotations, energy = local_step(displacement, rotations)
        history = [energy]
        # The energy is a difference of O(scale) terms: below this it is rounding.
        # (It can be negative: cotangent weights of obtuse angles are.)
        floor = 1e-13 * terms.energy_scale
        lbfgs = _Lbfgs(self.lbfgs_memory, system.factorization.solve)
        gradient = step = None
        iterations = 0
        while iterations < self.max_iterations and abs(history[-1]) > floor:
            # Half the gradient at d, by the envelope theorem that of E(·, R) for
            # the rotations of d: Q d − the load of the handles and of R.
            if loads is None:
                loads = terms.loads(rotations)
            previous_gradient = gradient
            gradient = system.residual(displacement, moved, extra(loads))
            loads = None
            if step is not None:
                lbfgs.update(step, gradient - previous_gradient)
            direction = lbfgs.direction(gradient)
            slope = 2.0 * np.vdot(gradient, direction)
            # Backtracking to Armijo's sufficient decrease. The unaccelerated step
            # (length 1 without history) always passes it, so only an accelerated
            # direction can trip this safeguard.
            length = 1.0
            while True:
                candidate = displacement + length * direction
                candidate_rotations, candidate_energy = local_step(candidate, rotations)
                sufficient = candidate_energy <= energy + _ARMIJO * length * slope
                if sufficient or length <= _SHORTEST_STEP:
                    break
                length *= 0.5
            if candidate_energy > energy:
                positions[unknown] = rest + displacement  # no descent left but rounding
                break
            iterations += 1
            step = candidate - displacement
            displacement, rotations, energy = candidate, candidate_rotations, candidate_energy
            history.append(energy)
            if self.tolerance > 0 and history[-2] - energy <= self.tolerance * abs(history[-2]):
                break
        self._previous = (displacement, rotations)
        self.stats.iterations = iterations
        self.stats.energy_history = history
        self.stats.energy = history[-1]

    def _harmonic_rotations(self, targets):
        """Rotations of the active cells for the harmonic initial guess, (9, cells) component-major.

        Each connected handle group's best rotation (Kabsch: closest rotation to
        Σ (u − ū)(v − v̄)ᵀ) becomes a rotation vector on its vertices; anchors and
        fixed vertices carry zero; the factored ARAP system, which is the
        Laplacian with exactly these boundary values, interpolates it
        harmonically over the unknowns [Zayer et al. 2005].
        """
        groups = self._handle_groups
        count = groups.max() + 1 if len(groups) else 0
        sizes = np.bincount(groups, minlength=count)[:, None]
        rest = self.rest[self.handles]
        rest_centered = rest - (scatter_sum(groups, rest, count) / sizes)[groups]
        target_centered = targets - (scatter_sum(groups, targets, count) / sizes)[groups]
        outer = target_centered[:, :, None] * rest_centered[:, None, :]
        group_rotations = closest_rotations(scatter_sum(groups, outer, count))
        handle_vectors = vector_from_rotation(group_rotations)[groups]
        vectors = np.zeros_like(self.rest)
        vectors[self.handles] = handle_vectors
        vectors[self.unknown] = self._arap.solve(handle_vectors)
        return to_components(rotation_from_vector(vectors[self._arap_terms.active]))

    def _soft_penalty_energy(self, positions, targets):
        if self.constraints == "hard":
            return 0.0
        anchors = self._soft_anchors
        gap = np.concatenate(
            [positions[anchors] - self.rest[anchors], positions[self.handles] - targets]
        )
        return self.soft_weight**2 * float((gap**2).sum())
