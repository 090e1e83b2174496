"""LaplacianDeformer: bind once, deform for any handle targets.

Three energies over the deformed positions V' (n, 3), with anchors fixed at
rest and handles at their targets (hard: eliminated exactly; soft: the report's
weighted least squares, a penalty w² ‖v'_c − u_c‖² per constrained vertex):

- ``naive`` — the report's method, L̄ᵀL̄ normal equations (methods/naive.py);
- ``lse`` — Laplacian Surface Editing [Sorkine et al. 2004, §4], factored or
  by block PCG, with the paper's scale correction (methods/lse.py);
- ``arap`` — As-Rigid-As-Possible [Sorkine and Alexa 2007], local/global
  iterations accelerated by L-BFGS and warm-started (methods/arap.py).

This module validates the input, gives every vertex its role (a ``Problem``,
problem.py), hands it to the method's solver and keeps the statistics. What
is solved is only the part that can move: vertices outside ``roi``, in a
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
from .laplacian import cotangent_edge_weights, edge_index, uniform_edge_weights
from .methods import SOLVERS
from .options import DeformOptions
from .problem import Problem
from .refinement import Refinement
from .scatter import scatter_sum
from .solvers import resolve_backend

# The options ``LaplacianDeformer`` took positionally after `handles` before
# DeformOptions existed, in that order: scripts that pass them so keep working.
_POSITIONAL = (
    "method",
    "weights",
    "roi",
    "constraints",
    "soft_weight",
    "backend",
    "max_iterations",
    "tolerance",
    "scale_correction",
    "initial_guess",
    "lbfgs_memory",
    "affine_groups",
    "lse_solver",
    "keep_negative_weights",
)
_OPTION_NAMES = frozenset(field.name for field in dataclasses.fields(DeformOptions))
# A result is written by slices (one per run of consecutive unknowns) while there
# is at most one run per this many unknowns, else through their flat entries: a
# run costs ~5 µs, a flat entry ~3 ns. Measured with the rest copied first (its
# share of every deform), medians: a tube's one run 0.24 against 0.74 ms at 100k
# vertices, 5.4 against 13.2 ms at 1M; 235 runs of 134k unknowns 1.33 against
# 1.12 ms.
_UNKNOWNS_PER_RUN = 1024


@dataclasses.dataclass
class DeformerStats:
    """What a bind and the latest ``deform`` did. Times are in seconds.

    ``lse_solver`` is "direct" or "iterative" for ``lse`` (empty otherwise);
    ``bind_cg_iterations`` and ``cg_iterations`` are the conjugate-gradient
    iterations of the iterative solver's bind (its affine responses) and of the
    latest ``deform`` (0 when it needed no solve); for ``arap``'s converged
    solve, its Hessian products (arap_newton.py). ``backend`` names the
    backends the bind's factorizations used, joined by "+" in the order they
    were factored (e.g. "cholmod+supernodal").

    ``result`` says what the latest ``deform`` returned: "converged" (``arap``'s
    stopping rule held; ``naive`` and ``lse`` always, their system solved; the
    handles at rest, the rest shape), "capped" (``arap``: ``max_iterations``
    reached first), "interactive" (``interactive=True``: ``arap``'s fixed budget) or
    "refined" (``refinement()`` converged from the interactive shape).
    ``iterations`` are ``arap``'s Newton iterations of a converged solve or its
    L-BFGS iterations of an interactive one; ``converged`` whether the stopping
    rule held; ``last_step`` the last iteration's largest vertex move relative
    to the bounding-box diagonal. ``drag_model`` is what ``arap``'s interactive
    deforms run, "iterations" or "subspace" ("auto" resolved; "" for the other
    methods); with "subspace" an interactive deform's ``iterations`` and
    ``energy_history`` are the reduced model's (arap_subspace.py), whose size
    ``subspace_controls`` and ``subspace_clusters`` give (0 without it);
    ``subspace_out_of_memory`` is True when "subspace" was chosen but the
    model found no room at ``prepare_drag`` (drags then run "iterations").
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
    result: str = ""
    converged: bool = False
    last_step: float = 0.0
    drag_model: str = ""
    subspace_controls: int = 0
    subspace_clusters: int = 0
    subspace_out_of_memory: bool = False

    def as_dict(self):
        return dataclasses.asdict(self)


class LaplacianDeformer:
    """Detail-preserving deformation of a triangle mesh; see the module docstring.

    Parameters
    ----------
    vertices : (n, 3) float64 rest positions
    triangles : (m, 3) int vertex indices (triangles repeating an index are dropped)
    anchors : int indices that stay at rest
    handles : int indices (distinct) whose targets ``deform`` takes, in this order
    options : optional DeformOptions (options.py); option keywords given as
        well are applied on top of it (``options.replace``). Every option can
        also be given by keyword, and the first ones positionally in the order
        below, as before options existed.
    method : "naive" | "lse" | "arap"
    weights : "cotangent" | "uniform"
    roi : optional int indices, the only vertices allowed to move (handles always may)
    constraints : "hard" (exact) | "soft" (penalty with `soft_weight`)
    soft_weight : float > 0, the weight w of the report's augmented rows
    backend : "auto" (chosen per system, solvers.py) | "supernodal" | "cholmod" | "superlu"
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
        libigl does, except where they make a rest cell indefinite (arap_energy.py):
        the same energy as libigl's, for comparing with it
    affine_groups : optional (len(handles),) int ≥ 0, the group of each handle
        vertex when the handles move as groups of affine maps (``deform_affine``);
        ``naive`` and ``lse`` then precompute their responses to those maps
    lse_solver : ``lse`` only, how its 3n × 3n system is solved: "direct" (a
        Cholesky factor of it with `backend`: each solve a back-substitution,
        but the factor of this bi-Laplacian-like system takes minutes and
        gigabytes on 100k-vertex meshes), "iterative" (block conjugate
        gradients preconditioned by the naive factor, to a relative residual
        of 1e-12 or, stagnated, 1e-9; a solve that cannot get there falls
        back to "direct": a bind in half the memory or less, faster up to ~100k
        vertices; the affine responses are solved together at bind, so
        ``deform_affine`` costs the same, but each ``deform(targets)`` is an
        iterative solve, warm-started from the previous one, 10–100× a
        back-substitution) or "auto" (iterative from 20,000 unknown vertices,
        unless `affine_groups` are given and their responses would not be kept)
    drag_model : ``arap`` with hard constraints only, what ``deform(...,
        interactive=True)`` returns: "iterations" (L-BFGS iterations at full
        size), "subspace" (a reduced model, arap_subspace.py, built by
        ``prepare_drag`` or the first interactive deform: ~128 blended affine
        controls and ~512 rotation clusters, each drag step a few products of
        their size whatever the mesh's; its shape is further from the converged
        one) or "auto" (the default: "subspace" from
        ``methods.arap.SUBSPACE_FROM`` = 15,000 unknown vertices, where the
        iterations would take ~0.1 s a frame; ``stats.drag_model`` says which)

    Raises
    ------
    ValueError on malformed input, no constraints, an anchor that is also a
    handle, a system singular to working precision, or (``lse``) a movable
    part (triangles joined by edges) held by collinear points only.
    """

    def __init__(
        self,
        vertices,
        triangles,
        anchors,
        handles,
        *positional,
        options=None,
        roi=None,
        affine_groups=None,
        **keywords,
    ):
        start = time.perf_counter()
        keywords = _keywords(positional, keywords, roi=roi, affine_groups=affine_groups)
        roi, affine_groups = keywords.pop("roi"), keywords.pop("affine_groups")
        if options is None:
            options = DeformOptions.from_keywords(**keywords)
        elif not isinstance(options, DeformOptions):
            raise ValueError(f"options must be a DeformOptions, got {type(options).__name__}")
        elif keywords:
            _check_option_names(keywords)
            options = options.replace(**keywords)
        self.options = options
        self.rest = validation.as_vertices(vertices)
        count = len(self.rest)
        all_triangles = validation.as_triangles(triangles, count)
        repeated = validation.repeats_an_index(all_triangles)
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
        # Resolved here so that a backend that is not installed fails before any
        # work; "auto" is then chosen per system (systems.build_system).
        self.backend = options.backend
        resolved = resolve_backend(options.backend)

        self.stats = DeformerStats(
            method=options.method,
            weights=options.weights,
            constraints=options.constraints,
            backend=resolved,
            vertices=count,
            triangles=len(self.triangles),
            dropped_triangles=int(repeated.sum()),
        )
        self._origin, self._unit = _frame(self.rest)
        normalized = (self.rest - self._origin) / self._unit
        self._normalized = normalized
        normalized_diagonal = float(np.linalg.norm(np.ptp(normalized, axis=0))) or 1.0
        self.diagonal = normalized_diagonal * self._unit

        if options.weights == "cotangent":
            edges, edge_weights, mollified = cotangent_edge_weights(normalized, self.triangles)
        else:
            edges, edge_weights, mollified = uniform_edge_weights(self.triangles)
        self.stats.mollified_triangles = mollified
        self.edges, self.edge_weights = edges, edge_weights
        self.affine_groups, self.affine_group_count = self._affine_groups(affine_groups)
        self.problem = self._problem(roi)
        self.unknown = self.problem.unknown
        self.stats.unknowns = len(self.unknown)
        # Every result is these plus the solvers' displacements: gathered once here,
        # not at every deform (a gather by index costs a drag's frame what a whole
        # pass over the array does several times over).
        self._unknown_rest = self.rest[self.unknown]
        # Where the unknowns are a few runs of consecutive vertices (a generated
        # mesh's often one: a tube's, a grid's) a result is written by slices, else
        # through the unknowns' entries of the flattened (n, 3) positions, twice as
        # fast as by rows (0.7 against 1.5 ms at 100k).
        self._unknown_runs = _runs(self.unknown, max(1, len(self.unknown) // _UNKNOWNS_PER_RUN))
        self._unknown_entries = None
        if self._unknown_runs is None:
            self._unknown_entries = (3 * self.unknown[:, None] + np.arange(3)).ravel()
        self._solver = None
        self._generation = 0  # deforms and finished refinements so far
        self._refinable = None  # (targets, local targets) of an interactive arap result
        if len(self.unknown):
            self._solver = SOLVERS[options.method](self.problem, self.stats)
        self.stats.bind_seconds = time.perf_counter() - start

    def __getattr__(self, name):
        """Each option reads as an attribute too (``deformer.method``), as before options."""
        if name in _OPTION_NAMES:
            return getattr(self.options, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # Roles -----------------------------------------------------------------

    def _problem(self, roi):
        """Every vertex's role, and the Problem the method's solver binds."""
        count = len(self.rest)
        edges = self.edges
        adjacency = sp.csr_matrix(
            (np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())), shape=(count, count)
        )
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
        component_count, labels = connected_components(adjacency, directed=False)
        component_pinned = np.bincount(labels, weights=pinned, minlength=component_count) > 0
        floating = in_triangle & ~component_pinned[labels]
        self.stats.loose_vertices = int((~in_triangle).sum())
        self.stats.unconstrained_vertices = int(floating.sum())
        self.stats.unconstrained_components = len(np.unique(labels[floating]))

        unknown = movable & in_triangle & ~floating
        if self.options.constraints == "hard":
            unknown &= ~(anchor | handle)
        unknown_indices = np.flatnonzero(unknown)
        if self.options.method == "lse" and len(unknown_indices):
            self._check_lse_pinning(unknown_indices, pinned)
        problem = Problem(
            rest=self._normalized,
            triangles=self.triangles,
            anchors=self.anchors,
            handles=self.handles,
            unknown=unknown_indices,
            # The rows and cells that can change: the unknowns and their neighbours.
            near_unknown=unknown | (adjacency @ unknown.astype(float) > 0),
            soft_anchors=self.anchors[unknown[self.anchors]],
            edges=edges,
            edge_weights=self.edge_weights,
            diagonal=float(np.linalg.norm(np.ptp(self._normalized, axis=0))) or 1.0,
            affine_groups=self.affine_groups,
            affine_group_count=self.affine_group_count,
            keep_affine_responses=False,
            options=self.options,
            backend=self.backend,
        )
        solver = SOLVERS[self.options.method]
        wanted = self.affine_groups is not None and len(self.handles) > 0
        if wanted and hasattr(solver, "response_bytes"):
            fits = solver.response_bytes(problem) <= affine.AFFINE_RESPONSE_BYTES
            problem = dataclasses.replace(problem, keep_affine_responses=fits)
        return problem

    def _check_lse_pinning(self, unknown, pinned):
        """LSE leaves a similarity free unless 3 non-collinear points hold each part.

        A part is a set of triangles connected through shared edges: two parts
        that meet at one vertex (a bowtie) each turn and scale freely about it,
        and the system is singular however the other part is held. The points
        holding a part are its pinned vertices and the vertices it shares with
        other parts. This null space is LSE's energy's own (a similarity of the
        part leaves it unchanged), not the weights': mollifying degenerate
        triangles, which keeps cotangent weights finite, cannot remove it.
        """
        triangles = self.triangles
        parts, count = _edge_connected_parts(triangles, len(self.rest))
        pairs = np.unique(
            np.stack([np.repeat(parts, 3), triangles.ravel()], axis=1), axis=0
        )  # (part, vertex), each once
        shared = np.bincount(pairs[:, 1], minlength=len(self.rest)) > 1
        moving = np.zeros(count, dtype=bool)
        is_unknown = np.zeros(len(self.rest), dtype=bool)
        is_unknown[unknown] = True
        moving[pairs[is_unknown[pairs[:, 1]], 0]] = True
        checked = np.flatnonzero(moving)
        holding = pairs[(pinned | shared)[pairs[:, 1]] & moving[pairs[:, 0]]]
        held = _spreads(holding[:, 0], self._normalized[holding[:, 1]], count)[checked]
        own = _spreads(pairs[:, 0], self._normalized[pairs[:, 1]], count)[checked]
        # Free: a part held at one point that has any extent (it turns about the
        # point), or held on one line that it leaves (it turns about the line). A
        # needle on its holding line turns nothing by more than its width.
        at_a_point = (held[:, 2] <= 1e-14) & (own[:, 2] > 1e-14)
        on_a_line = (held[:, 1] <= 1e-14) & (own[:, 1] > 1e-14)
        collinear = int((at_a_point | on_a_line).sum())
        if collinear:
            raise ValueError(
                "method 'lse' needs at least three non-collinear anchor or handle vertices "
                f"holding each movable part (triangles joined by edges); {collinear} part(s) "
                "have fewer (add anchors, join parts that meet at one vertex, or use 'arap' "
                "or 'naive')"
            )

    def _affine_groups(self, affine_groups):
        """The validated (h,) int64 groups and their count, or (None, 0)."""
        if affine_groups is None:
            return None, 0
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
        return groups, int(groups.max()) + 1 if len(groups) else 0

    # Deformation -----------------------------------------------------------

    def deform_affine(self, transforms, warm_start=True, interactive=False):
        """Deformed positions with each handle group moved by its affine map.

        The same as ``deform`` of the transformed handle rest positions; for
        ``naive`` and ``lse`` a product with the responses bind precomputed.

        Parameters
        ----------
        transforms : (k, 4, 4) or (k, 3, 4) float64, one affine map per group of
            ``affine_groups`` (acting on column vectors; a bottom row must be
            0 0 0 1: a projective map is refused)
        warm_start, interactive : as for ``deform``

        Returns
        -------
        (n, 3) float64 positions (a new array)
        """
        if self.affine_groups is None:
            raise ValueError("deform_affine needs the affine_groups given at bind")
        transforms = validation.as_transforms(transforms, self.affine_group_count)
        targets = affine.transformed(self.rest[self.handles], self.affine_groups, transforms)
        # The same maps in the solvers' frame y = (x − o) / s: A y + (A o + t − o) / s.
        linear, shift = transforms[:, :3, :3], transforms[:, :3, 3]
        local = np.concatenate(
            [linear, ((linear @ self._origin + shift - self._origin) / self._unit)[:, :, None]],
            axis=2,
        )
        return self._deform(targets, warm_start, interactive, local)

    def deform(self, handle_targets, warm_start=True, interactive=False):
        """Deformed positions for the handle targets.

        Parameters
        ----------
        handle_targets : (len(handles), 3) float64, in the order of ``handles``
        warm_start : ``arap`` and the iterative ``lse``; False starts from the rest
            shape instead of the previous result, for reproducible one-shot
            deformations (``lse`` differs only within its solver's tolerance);
            a converged ``arap`` solve lands in the minimum nearest its start,
            which after a long move need not be the cold start's (ARAP's energy
            is not convex: methods/arap.py)
        interactive : ``arap`` only (the others ignore it): return a shape
            fast enough for a drag instead of the converged one, as
            ``stats.drag_model`` says: ``methods.arap.INTERACTIVE_ITERATIONS``
            L-BFGS iterations from the warm start ("iterations") or the reduced
            model's (arap_subspace.py, "subspace"); ``stats.result`` says which
            shape was returned

        Returns
        -------
        (n, 3) float64 positions (a new array)
        """
        targets = validation.as_targets(handle_targets, len(self.handles))
        return self._deform(targets, warm_start, interactive)

    def _deform(self, targets, warm_start, interactive=False, transforms=None):
        start = time.perf_counter()
        # Any deform makes an earlier refinement stale (it would overwrite this result).
        self._generation += 1
        self._refinable = None
        positions = self.rest.copy()
        positions[self.handles] = targets
        self._fresh_stats()
        solver = self._solver
        if not (targets - self.rest[self.handles]).any():
            # With the handles at rest the rest shape is every method's solution (for
            # ARAP the minimum its clamped weights, or the fixed point its rest-stable
            # ones, make it): return it exactly, not an iterate converging to it from
            # where the last drag left.
            self._rest_shown()
        elif solver is not None:
            local_targets = (targets - self._origin) / self._unit
            # An overflow is a motion too far for float64, not a result: it stops the
            # solve with one clear error instead of warnings and a non-finite mesh.
            try:
                with np.errstate(over="raise", invalid="raise"):
                    if transforms is not None and hasattr(solver, "deform_affine"):
                        displacement = solver.deform_affine(local_targets, transforms, warm_start)
                    else:
                        displacement = solver.deform(local_targets, warm_start, interactive)
                    self._write_unknowns(positions, displacement)
            except FloatingPointError as error:
                solver.reset()
                raise _too_far(local_targets, error) from error
            self._energies_to_mesh_units()
            if self.stats.result == "interactive":
                self._refinable = (targets, local_targets)
        self.stats.deform_calls += 1
        self.stats.solve_seconds = time.perf_counter() - start
        self.stats.max_residual = self.residual(positions, targets)
        return positions

    def prepare_drag(self):
        """Build now what interactive deforms need, so that a drag's first frame does not wait.

        ``arap``'s reduced model when ``stats.drag_model`` is "subspace" (otherwise
        nothing): built at the first ``deform(..., interactive=True)`` if not here,
        so that a caller that never drags does not pay for it. Its time joins
        ``stats.bind_seconds``. The extension's Bind calls this.
        """
        if self._solver is not None and hasattr(self._solver, "prepare_drag"):
            self.stats.bind_seconds += self._solver.prepare_drag()

    def forget_warm_start(self):
        """Take the rest shape as the one shown, as a deform with every handle at rest does.

        For a caller that shows the rest shape without a deform (the Blender
        layer, for Empties back at their bind pose within its tolerance): the
        next deform starts cold, not from a shape that is no longer shown, and
        ``stats`` describe the rest shape (exact: ``result`` "converged"), so
        that no caller refines or re-solves the last drag's interactive shape
        and no earlier refinement may write over it.
        """
        self._generation += 1
        self._refinable = None
        self._fresh_stats()
        self._rest_shown()

    def _fresh_stats(self):
        """A deform's stats before its solve: a final shape, no iterations yet."""
        self.stats.iterations = 0
        self.stats.cg_iterations = 0
        self.stats.energy_history = []
        self.stats.result, self.stats.converged, self.stats.last_step = "converged", True, 0.0

    def _rest_shown(self):
        """The rest shape's energy, and no warm start left from an earlier deform."""
        self.stats.energy = 0.0
        if self._solver is not None:
            self._solver.reset()

    def refinement(self):
        """The converged shape of the last deform, in pieces, for its interactive shape's targets.

        For a drag that stopped: ``arap``'s converged solve (Newton–CG, as a
        ``deform`` without `interactive` runs it) of the last
        ``deform(..., interactive=True)``'s targets, in pieces of bounded cost to
        be run whenever there is time (refinement.py). It starts cold, as a
        frame change does, so that its shape is a render's exactly: ARAP's
        energy is not convex, and from a drag's shape the solve can land in
        another minimum (methods/arap.py). Its previews are below the drag
        shape's energy.

        Returns
        -------
        Refinement, whose ``positions`` (n, 3) float64 are set once it finished;
        ``stats`` then describe it (``result`` "refined", or "capped"). On the
        way its ``take_preview()`` gives the latest shape the solve reached.

        Raises
        ------
        ValueError unless the last deform was an interactive ``arap`` one with
        the handles off rest (then every other deform gives its final shape).
        """
        if self._refinable is None:
            raise ValueError("nothing to refine: the last deform was not an interactive arap one")
        targets, local_targets = self._refinable
        generation = self._generation
        kept = [None]  # the displacement of the last iterate kept and not yet previewed

        def accepted(displacement, _energy):
            kept[0] = displacement

        pieces = self._solver.refinement(local_targets, accepted)

        def positions_of(displacement):
            positions = self.rest.copy()
            positions[self.handles] = targets
            self._write_unknowns(positions, displacement)
            return positions

        def preview():
            displacement, kept[0] = kept[0], None
            return None if displacement is None else positions_of(displacement)

        def finish(displacement, seconds):
            positions = positions_of(displacement)
            self._energies_to_mesh_units()
            self.stats.solve_seconds = seconds
            self.stats.max_residual = self.residual(positions, targets)
            # Converged now: nothing is left to refine, and no other refinement of the
            # same deform may follow from this one's result.
            self._refinable = None
            self._generation += 1
            return positions

        def current():
            return self._generation == generation

        return Refinement(
            pieces, finish, current, lambda error: _too_far(local_targets, error), preview
        )

    def _write_unknowns(self, positions, displacement):
        """Set the unknowns' rows of `positions` (n, 3) from the solvers' (u, 3) `displacement`
        (not modified)."""
        if self._unknown_runs is None:
            moved = displacement * self._unit
            moved += self._unknown_rest
            positions.reshape(-1)[self._unknown_entries] = moved.reshape(-1)
            return
        for first, stop, row in self._unknown_runs:
            rows = slice(row, row + stop - first)
            written = positions[first:stop]
            np.multiply(displacement[rows], self._unit, out=written)
            written += self._unknown_rest[rows]

    def _energies_to_mesh_units(self):
        # Energies are quadratic in lengths: back from the solvers' frame.
        self.stats.energy *= self._unit * self._unit
        self.stats.energy_history = [
            energy * self._unit * self._unit for energy in self.stats.energy_history
        ]

    def residual(self, positions, handle_targets):
        """Largest distance of an anchor from rest or a handle from its target.

        By ``hypot``, whose squares neither overflow nor underflow.
        """
        gaps = [positions[self.handles] - handle_targets]
        gaps.append(positions[self.anchors] - self.rest[self.anchors])
        errors = [np.hypot(np.hypot(gap[:, 0], gap[:, 1]), gap[:, 2]) for gap in gaps]
        return float(max((e.max() for e in errors if len(e)), default=0.0))


def _too_far(local_targets, error):
    reach = np.abs(local_targets).max()
    return ValueError(
        f"the handle targets lie up to {reach:.1e} times the mesh's size from it: "
        f"too far to solve in floating point ({error})"
    )


def _edge_connected_parts(triangles, vertex_count):
    """Each triangle's part, the triangles connected through shared edges: (m,) int64, count."""
    edges, inverse = edge_index(triangles)
    count = len(triangles)
    corner_triangle = np.tile(np.arange(count), 3)
    size = count + len(edges)
    graph = sp.csr_matrix(
        (np.ones(len(inverse)), (corner_triangle, count + inverse)), shape=(size, size)
    )
    _, labels = connected_components(graph, directed=False)
    _, parts = np.unique(labels[:count], return_inverse=True)
    return parts.ravel(), int(parts.max()) + 1 if count else 0


def _spreads(groups, points, count):
    """The eigenvalues (ascending, (count, 3)) of each group's point covariance; 0 if empty."""
    counts = np.bincount(groups, minlength=count)[:, None, None]
    safe = np.maximum(counts, 1)
    mean = scatter_sum(groups, points, count)[:, :, None] / safe
    outer = scatter_sum(groups, points[:, :, None] * points[:, None, :], count) / safe
    return np.linalg.eigvalsh(outer - mean * np.swapaxes(mean, 1, 2))


def _frame(rest):
    """The origin o (3,) and unit s > 0 of the frame y = (x − o) / s every solver works in.

    o is the centre of the bounding box and s its largest side, so the solvers
    see a mesh of size 1 about 0 wherever and at whatever scale it sits: every
    method is then translation and scale equivariant, an energy that is a
    difference of O(size²) terms does not cancel against O(offset²) ones (ARAP
    at UTM coordinates), and no area or squared length under- or overflows
    (Heron's formula at 1e-90 or 1e160). Both come from min and max, which
    neither round nor overflow.
    """
    lower, upper = rest.min(axis=0), rest.max(axis=0)
    origin = 0.5 * lower + 0.5 * upper
    unit = float(np.max(upper - lower))
    if not unit > 0 or not np.isfinite(unit):
        unit = float(np.max(np.abs(rest))) or 1.0
    return origin, unit


def _runs(indices, most):
    """[(first, stop, row)]: the runs of consecutive sorted `indices` (k,) int64, each
    the vertices first…stop − 1 at rows row… of the unknowns; None beyond `most` runs."""
    if len(indices) == 0:
        return []
    starts = np.flatnonzero(np.diff(indices) != 1) + 1
    if len(starts) + 1 > most:
        return None
    rows = np.concatenate([[0], starts])
    ends = np.concatenate([starts, [len(indices)]])
    return [
        (int(indices[row]), int(indices[end - 1]) + 1, int(row))
        for row, end in zip(rows, ends, strict=True)
    ]


def _keywords(positional, keywords, **named):
    """Every option and bind argument by name: `positional` ones in _POSITIONAL's order."""
    if len(positional) > len(_POSITIONAL):
        raise ValueError(
            f"LaplacianDeformer takes at most {4 + len(_POSITIONAL)} positional arguments, "
            f"got {4 + len(positional)}"
        )
    merged = dict(keywords)
    for name, value in named.items():
        if value is not None:
            merged[name] = value
    for name, value in zip(_POSITIONAL, positional, strict=False):
        if name in merged:
            raise ValueError(f"LaplacianDeformer got {name} both by position and by keyword")
        merged[name] = value
    merged.setdefault("roi", None)
    merged.setdefault("affine_groups", None)
    return merged


def _check_option_names(keywords):
    unknown = sorted(set(keywords) - _OPTION_NAMES)
    if unknown:
        raise ValueError(
            f"unknown option(s) {', '.join(unknown)}: "
            f"expected some of {', '.join(sorted(_OPTION_NAMES))}"
        )
