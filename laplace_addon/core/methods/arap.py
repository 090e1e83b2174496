"""As-Rigid-As-Possible surface modeling [Sorkine and Alexa 2007].

    E(V′) = min_R Σ_i Σ_{j ∈ N(i)} w_ij ‖(v′_i − v′_j) − R_i (v_i − v_j)‖²

(the energy and its local and global steps: arap_energy.py), minimized over the
unknowns two ways:

- converged (``deform``'s default): L-BFGS-accelerated local/global
  iterations while each still lowers the energy by a thousandth of it, then
  trust-region Newton–CG on E(V′) (arap_newton.py) until no vertex moves by
  more than ``options.tolerance`` of the bounding-box diagonal in an
  iteration whose inner solve was tight (arap_newton.py: its stopping rule),
  ``options.max_iterations`` Newton iterations at most. Its steps shrink by
  about the inner solves' forcing term each, so that rule lands within ~1e-5
  of the diagonal of the minimum at the default 1e-4 (measured: 6e-7 to 9e-6
  on the tubes, the Botsch–Sorkine cases but the bar and seven scans), where
  a step rule on local/global iterations would stop far from it (they crawl
  along the slow modes: a step of 1e-5 there leaves errors of 1e-2);
- interactive (``interactive=True``), as ``drag_model`` says ("auto": the
  second from SUBSPACE_FROM unknowns): INTERACTIVE_ITERATIONS local/global
  iterations accelerated by L-BFGS with the factor as its initial inverse
  Hessian (lbfgs.py: an unaccelerated step is exactly a local/global
  iteration), with Armijo backtracking ("iterations"); or the reduced model's
  (arap_subspace.py, "subspace"), built by ``prepare_drag`` or the first
  interactive deform.

``refinement`` runs the converged solve of the last (interactive) result's
targets as a generator of pieces, for a caller that has time only in slices (a
drag that stopped: core/refinement.py), cold, as a render solves.

Both start from the previous result (warm start) or, cold, from the harmonic
guess (each handle group's best rotation, interpolated over the mesh [Zayer et
al. 2005]) or the rest shape. ARAP's energy is not convex: a converged result
from a warm start lies in the minimum nearest the previous one, which after a
long move need not be the cold start's (``refinement`` gives examples).

Negative cotangent weights are raised to zero unless ``keep_negative_weights``
(arap_energy.py says why).

Inputs: a ``Problem``; ``deform`` takes the (h, 3) handle targets and
returns the (u, 3) displacement of the unknowns; ``stats`` gets what was
returned (``result``), the iterations and the energy history.
"""

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .. import arap_newton
from ..arap_energy import ArapTerms, rest_stable_weights
from ..arap_subspace import ArapSubspace
from ..inner import inner
from ..laplacian import laplacian_from_edges
from ..lbfgs import ARMIJO, SHORTEST_STEP, Lbfgs
from ..pieces import finished, named
from ..rotations import closest_rotations, rotation_from_vector, to_components, vector_from_rotation
from ..scatter import scatter_sum
from ..systems import build_system

# What an interactive deform runs: L-BFGS iterations from the warm start, the
# cost of the solve a drag had before the converged solve existed.
INTERACTIVE_ITERATIONS = 10
# ``drag_model="subspace"``: the reduced model's L-BFGS iterations per deform at
# most (each costs two products with its (3·clusters, 4·controls) matrix). Three
# cost what four local/global iterations did and leave a drag nearer the
# converged shape (the 24-step drags: tube-50k 19.6% of the diagonal and 4.69×
# its energy against 20.2% and 5.02×, the cactus 5.2% and 1.71× against 29% and
# 2.18×); two save a tenth of a frame but fall behind on coarse drags (twelve
# steps of 7.5°: 20% of the diagonal from the converged bend of a 20k tube in
# Blender, against 15% for the four and 12% for the three).
SUBSPACE_ITERATIONS = 3
# ``drag_model="auto"`` builds the reduced model from this many unknowns: there
# the interactive iterations take ~0.1 s a frame (tubes, engine alone, 2 shared
# cores: 57 ms at 5k vertices, 96 ms at 10k, 115 ms at 15k, 131 ms at 20k and
# 271 ms at 30k, against the reduced model's 9–12 ms at all five), while below
# it they stay that interactive and far closer to the converged shape (after the
# Botsch–Sorkine drags of 5–6k vertices: 1.01–1.04 times its energy, against
# 1.9–2.8 for the reduced model).
SUBSPACE_FROM = 15_000
# The converged solve's first phase: L-BFGS until an iteration lowers the energy
# by less than this fraction of it, for at most this many iterations. Back-
# substitutions (L-BFGS + Newton + CG iterations) against Newton from the start:
# tube-20k 48 + 18 + 113 against 39 + 181, the armadillo's turned head
# 48 + 19 + 144 against 31 + 268; tube-100k 87 + 37 + 334 against 75 + 346, no
# fewer, where the CG iterations of the last Newton steps dominate.
_NEWTON_FROM = 1e-3
_DESCENT_ITERATIONS = 100
# The rotations' Newton step tolerance (rad) of the converged solve's local steps.
_EXACT_ROTATIONS = 1e-7


def connected_groups(members, edges, vertex_count):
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


def drag_model(options, unknown_count):
    """What an interactive deform runs: "iterations" or "subspace" (``options.drag_model``
    resolved: "auto" by the size, hard constraints only for the reduced model)."""
    if options.constraints != "hard":
        return "iterations"
    if options.drag_model == "auto":
        return "subspace" if unknown_count >= SUBSPACE_FROM else "iterations"
    return options.drag_model


class ArapSolver:
    """The factored ARAP Laplacian and the energy's terms; warm-starts from the last result."""

    def __init__(self, problem, stats):
        self.problem = problem
        self.stats = stats
        options = problem.options
        rest, edges = problem.rest, problem.edges
        weights = problem.edge_weights
        if options.weights == "cotangent" and options.keep_negative_weights:
            weights = rest_stable_weights(rest, edges, weights)
        elif options.weights == "cotangent":
            weights = np.maximum(weights, 0.0)
        stats.clamped_weights = int((weights != problem.edge_weights).sum())
        laplacian = laplacian_from_edges(edges, weights, len(rest))
        self.terms = ArapTerms(rest, edges, weights, problem.near_unknown, problem.unknown)
        self.rest_load = (laplacian @ rest)[problem.unknown]
        self.system = build_system(problem, stats, 1, quadratic=laplacian, keep_matrix=True)
        self.unknown_rest = rest[problem.unknown]
        self.handle_groups = connected_groups(problem.handles, edges, len(rest))
        self.hessian = arap_newton.ReducedHessian(
            self.terms, self.system.matrix, problem.unknown, len(rest)
        )
        # The reduced model is built on first need (``prepare_drag``): a caller that
        # never drags (a script, the CLI, a render) does not pay for it.
        self.subspace = None
        stats.drag_model = drag_model(options, len(problem.unknown))
        self.previous = None
        self.previous_targets = None

    @property
    def previous(self):
        """(displacement (u, 3), rotations (9, cells)) of the last result, or None.

        After a reduced drag step the cells' rotations are its clusters', spread
        over the cells only when asked for (a refinement, a converged solve): a
        drag's frames never need them.
        """
        if self._unspread is not None:
            displacement, cluster_rotations = self._unspread
            rotations = self.subspace.cell_rotations(cluster_rotations)
            self._previous, self._unspread = (displacement, rotations), None
        return self._previous

    @previous.setter
    def previous(self, value):
        self._previous, self._unspread, self._drag_continues = value, None, False

    def reset(self):
        self.previous = None
        self.previous_targets = None

    def prepare_drag(self):
        """Build the reduced model if ``stats.drag_model`` is "subspace" and it is not built yet.

        Returns the seconds it took (0 when there was nothing to build).
        """
        if self.stats.drag_model != "subspace" or self.subspace is not None:
            return 0.0
        start = time.perf_counter()
        problem = self.problem
        groups, count = self.handle_groups, int(self.handle_groups.max()) + 1
        if problem.affine_groups is not None:
            groups, count = problem.affine_groups, problem.affine_group_count
        try:
            self.subspace = ArapSubspace(
                problem.rest,
                problem.edges,
                problem.unknown,
                problem.handles,
                self.terms,
                self.system,
                groups,
                count,
            )
        except MemoryError:
            # No room for the model beside the bind: drags run the full iterations,
            # which need none, instead of failing the same way at every frame.
            self.stats.drag_model = "iterations"
            self.stats.subspace_out_of_memory = True
            raise
        self.stats.subspace_controls = self.subspace.control_count
        self.stats.subspace_clusters = self.subspace.cluster_count
        return time.perf_counter() - start

    def deform(self, targets, warm_start=True, interactive=False):
        """The converged displacement, or with `interactive` INTERACTIVE_ITERATIONS'."""
        stats = self.stats
        if interactive and stats.drag_model == "subspace":
            self.prepare_drag()
            return self._subspace_deform(targets, warm_start)
        state = self._start(targets, warm_start)
        if interactive:
            displacement, rotations, history = finished(self._lbfgs(state, INTERACTIVE_ITERATIONS))
            stats.iterations = len(history) - 1
            stats.result, stats.converged, stats.last_step = "interactive", False, 0.0
            self.previous, self.previous_targets = (displacement, rotations), targets
            stats.energy_history, stats.energy = history, history[-1]
            return displacement
        result = finished(self._converging(state, self.hessian))
        return self._keep(result, "converged", targets)

    def _subspace_deform(self, targets, warm_start):
        """The reduced model's shape (arap_subspace.py), its drag begun at the last result.

        A drag continues while the last result is the model's own; any other (a
        converged or refined one, a reset) starts a new one there.
        """
        subspace, stats = self.subspace, self.stats
        if not warm_start or (self._previous is None and self._unspread is None):
            problem = self.problem
            subspace.start(problem.rest[problem.handles], problem.rest.copy())
        elif not self._drag_continues:
            displacement, rotations = self.previous
            positions = self._positions(self.previous_targets, displacement)
            subspace.start(self.previous_targets, positions, rotations)
        displacement, cluster_rotations = subspace.solve(targets, SUBSPACE_ITERATIONS)
        self.previous, self.previous_targets = None, targets
        self._unspread, self._drag_continues = (displacement, cluster_rotations), True
        history = subspace.state.history
        stats.iterations = len(history) - 1
        stats.result, stats.converged, stats.last_step = "interactive", False, 0.0
        # The reduced energy (E_c − τ·q): the model's, not E; the refinement evaluates E.
        stats.energy_history, stats.energy = history, history[-1]
        return displacement

    def refinement(self, targets, accepted=None):
        """The converged solve of the last (interactive) result's targets, in pieces: a generator.

        It yields each piece's name after it, pieces of bounded cost (``arap_newton.converging``)
        and returns the converged displacement (u, 3), which becomes the warm
        start, with ``stats.result`` "refined" (or "capped"). It linearizes with
        a Hessian of its own, so a deform between two pieces leaves it intact;
        the warm start it began from is not changed until it finishes.
        `accepted`, if given, is called with the displacement (u, 3) and energy of
        each iterate the solve keeps on the way below the interactive shape's
        energy, every one lower than the last: a preview never shows a worse shape.

        It starts cold, as a frame change or a render solves, so that the refined
        shape is theirs exactly: ARAP's energy is not convex, and from a drag's
        shape the solve can land in another minimum (after 12-step drags:
        tube-20k bent 22.5° from rest, 8% of the diagonal away; the bar twisted
        the last tenth of its 135°, 0.75%; after the reduced model's stiff
        shape, a 20k tube bent 90° in a real Blender, 6.6%). It is faster too,
        except after the smallest moves: from a long drag the shape carries errors
        in the slow modes the harmonic guess does not (the bar's full twist: 7
        Newton iterations cold, 100 from the drag's shape; tube-20k: 15 against
        29; a move of 3% of the bend from a converged shape: 15 against 12).
        """
        if accepted is not None:
            displacement, rotations = self.previous
            drag_shape = self._local_step_pieces(targets, displacement, rotations)
            shown = (yield from named("drag shape", drag_shape))[1]
            forward = accepted

            def accepted(displacement, energy):
                if energy < shown:
                    forward(displacement, energy)

        state = yield from named("start", self._start_pieces(targets, warm_start=False))
        hessian = arap_newton.ReducedHessian(
            self.terms, self.system.matrix, self.problem.unknown, len(self.problem.rest)
        )
        result = yield from self._converging(state, hessian, accepted=accepted)
        return self._keep(result, "refined", targets)

    def _keep(self, result, name, targets):
        """Record a ``NewtonResult`` as the warm start and in ``stats``: its displacement."""
        stats = self.stats
        stats.iterations, stats.cg_iterations = result.iterations, result.cg_iterations
        stats.converged, stats.last_step = result.converged, result.last_step
        stats.result = name if result.converged else "capped"
        self.previous, self.previous_targets = (result.displacement, result.rotations), targets
        stats.energy_history, stats.energy = result.history, result.history[-1]
        return result.displacement

    def _start(self, targets, warm_start):
        """Where an iteration begins: (targets, displacement, rotations, energy, loads).

        `loads` are those of `rotations` when already at hand (a warm start), else None.
        """
        return finished(self._start_pieces(targets, warm_start))

    def _start_pieces(self, targets, warm_start):
        """``_start`` in pieces: a generator, each a sparse product, a back-substitution
        or a local step's piece (``_local_step_pieces``)."""
        problem, options = self.problem, self.problem.options
        terms, system = self.terms, self.system
        if warm_start and self.previous is not None:
            # The previous rotations are the local step of the previous positions;
            # only the cells at the moved handles are off, and the first step
            # starts from them as it would from fresh ones, one local step cheaper.
            # Their loads give both the energy here and the first gradient.
            displacement, rotations = self.previous
            loads = terms.loads(rotations)
            yield "loads"
            positions = self._positions(targets, displacement)
            energy = terms.energy(positions, loads) + self._soft_penalty_energy(positions, targets)
            return targets, displacement, rotations, energy, loads
        rotations = None
        displacement = np.zeros_like(self.unknown_rest)
        if options.initial_guess == "harmonic":
            rotations = yield from named("harmonic rotations", self._harmonic_rotations(targets))
            loads = terms.loads(rotations)
            yield "loads"
            extra = self._extra(loads)
            yield "right-hand side"
            moved = targets - problem.rest[problem.handles]
            displacement = system.solve(moved, extra)
            yield "harmonic guess"
        local_step = self._local_step_pieces(targets, displacement, rotations)
        rotations, energy = yield from named("local step", local_step)
        return targets, displacement, rotations, energy, None

    def _positions(self, targets, displacement):
        """(n, 3) positions with the handles at `targets` and the unknowns displaced."""
        problem = self.problem
        positions = problem.rest.copy()
        positions[problem.handles] = targets
        positions[problem.unknown] = self.unknown_rest + displacement
        return positions

    def _extra(self, loads):
        return self.terms.right_hand_side(loads) - self.rest_load

    def _local_step(self, targets, displacement, previous, step_tolerance=None):
        """E(V′) = min_R E(V′, R) at the displacement d, and its rotations."""
        return finished(self._local_step_pieces(targets, displacement, previous, step_tolerance))

    def _local_step_pieces(self, targets, displacement, previous, step_tolerance=None):
        """``_local_step`` in pieces (``ArapTerms.local_step_pieces``'s): a generator."""
        positions = self._positions(targets, displacement)
        pieces = self.terms.local_step_pieces(positions, previous, step_tolerance)
        rotations, energy = yield from pieces
        return rotations, energy + self._soft_penalty_energy(positions, targets)

    def _gradient(self, targets, displacement, loads):
        """A quarter of the energy's gradient in d (arap_newton.py), by the envelope
        theorem that of E(·, R) for the rotations R of `loads`: Q d − the load of
        the handles and of R."""
        moved = targets - self.problem.rest[self.problem.handles]
        return self.system.residual(displacement, moved, self._extra(loads))

    def _lbfgs(self, state, iterations, memory=None, stall=0.0, accepted=None):
        """`iterations` L-BFGS-accelerated local/global iterations from `state` (``_start``).

        A generator of pieces (pieces.py: the loads, the gradient, the
        direction's loops and back-substitution, each trial's local step)
        returning the displacement, its rotations and the energy history. Stops
        early when no descent is left but rounding, or after an iteration that
        lowered the energy by less than `stall` of it. `accepted` as
        ``arap_newton.converging``'s.
        """
        targets, displacement, rotations, energy, loads = state
        terms, options = self.terms, self.problem.options
        history = [energy]
        # The energy is a difference of O(scale) terms: below this it is rounding.
        # (It can be negative: cotangent weights of obtuse angles are.)
        floor = 1e-13 * terms.energy_scale
        memory = options.lbfgs_memory if memory is None else memory
        lbfgs = Lbfgs(memory, self.system.factorization.solve)
        gradient = step = None
        while len(history) <= iterations and abs(history[-1]) > floor:
            if loads is None:
                loads = terms.loads(rotations)
                yield "loads"
            previous_gradient = gradient
            gradient = self._gradient(targets, displacement, loads)
            loads = None
            yield "gradient"
            if step is not None:
                lbfgs.update(step, gradient - previous_gradient)
            direction = -(yield from named("direction", lbfgs.product_pieces(gradient)))
            slope = 4.0 * inner(gradient, direction)  # E's gradient is 4 g
            # Backtracking to Armijo's sufficient decrease. The unaccelerated step
            # (length 1 without history) always passes it, so only an accelerated
            # direction can trip this safeguard.
            length = 1.0
            while True:
                candidate = displacement + length * direction
                trial = self._local_step_pieces(targets, candidate, rotations)
                candidate_rotations, candidate_energy = yield from named("local step", trial)
                sufficient = candidate_energy <= energy + ARMIJO * length * slope
                if sufficient or length <= SHORTEST_STEP:
                    break
                length *= 0.5
            if candidate_energy > energy:
                break  # no descent left but rounding
            step = candidate - displacement
            gain = energy - candidate_energy
            displacement, rotations, energy = candidate, candidate_rotations, candidate_energy
            history.append(energy)
            if accepted is not None:
                accepted(displacement, energy)
            if gain < stall * abs(energy):
                break
        return displacement, rotations, history

    def _converging(self, state, hessian, step_tolerance=None, accepted=None):
        """The converged solve from `state`, a generator of pieces returning a ``NewtonResult``.

        Far from the minimum Newton's quadratic model is poor (the rotations turn
        within a step) and its trust region admits short steps only, where a
        local/global iteration, one back-substitution, still lowers the energy
        by a good fraction: L-BFGS runs until it gains less than _NEWTON_FROM
        of the energy in an iteration, then Newton–CG, linearized in `hessian`,
        to `step_tolerance` (None: ``options.tolerance``); `accepted` gets each
        iterate kept on the way (``arap_newton.converging``).
        """
        options = self.problem.options
        if step_tolerance is None:
            step_tolerance = options.tolerance
        descent = self._lbfgs(state, _DESCENT_ITERATIONS, stall=_NEWTON_FROM, accepted=accepted)
        displacement, rotations, history = yield from named("descent", descent)
        state = (state[0], displacement, rotations, history[-1], None)
        newton = self._newton(state, step_tolerance, options.max_iterations, hessian, accepted)
        result = yield from newton
        result.history[:1] = history
        return result

    def _newton(self, state, step_tolerance, max_iterations, hessian, accepted=None):
        """Newton–CG (arap_newton.py) from `state` to the step tolerance, linearized in
        `hessian` (a ``ReducedHessian``): a generator of pieces returning a ``NewtonResult``."""
        targets, displacement, rotations, energy, _ = state
        terms = self.terms

        def gradient_at(displacement, rotations):
            loads = terms.loads(rotations)
            yield "loads"
            return self._gradient(targets, displacement, loads)

        def energy_at(displacement, rotations):
            # Newton's steps are long: the rotations are refined to rounding, so that
            # the energy the line search compares is the eliminated one.
            return self._local_step_pieces(targets, displacement, rotations, _EXACT_ROTATIONS)

        return arap_newton.converging(
            hessian,
            self.system.factorization.solve,
            gradient_at,
            energy_at,
            displacement,
            rotations,
            energy,
            lambda displacement: self._positions(targets, displacement),
            self.problem.diagonal,
            step_tolerance,
            max_iterations,
            accepted=accepted,
        )

    def _harmonic_rotations(self, targets):
        """The harmonic initial guess's rotations of the active cells: a generator of pieces.

        It returns them (9, cells) component-major, after three pieces: the groups'
        rotations, their interpolation (a back-substitution), and the cells' rotations
        from the interpolated vectors.

        Each connected handle group's best rotation (Kabsch: closest rotation to
        Σ (u − ū)(v − v̄)ᵀ) becomes a rotation vector on its vertices; anchors and
        fixed vertices carry zero; the factored ARAP system, which is the
        Laplacian with exactly these boundary values, interpolates it
        harmonically over the unknowns [Zayer et al. 2005].
        """
        problem, groups = self.problem, self.handle_groups
        count = groups.max() + 1 if len(groups) else 0
        sizes = np.bincount(groups, minlength=count)[:, None]
        rest = problem.rest[problem.handles]
        rest_centered = rest - (scatter_sum(groups, rest, count) / sizes)[groups]
        target_centered = targets - (scatter_sum(groups, targets, count) / sizes)[groups]
        outer = target_centered[:, :, None] * rest_centered[:, None, :]
        group_rotations = closest_rotations(scatter_sum(groups, outer, count))
        yield "groups"
        handle_vectors = vector_from_rotation(group_rotations)[groups]
        vectors = np.zeros_like(problem.rest)
        vectors[problem.handles] = handle_vectors
        vectors[problem.unknown] = self.system.solve(handle_vectors)
        yield "interpolated"
        rotations = to_components(rotation_from_vector(vectors[self.terms.active]))
        yield "cells"
        return rotations

    def _soft_penalty_energy(self, positions, targets):
        """The penalty in E's units: 2 w² Σ ‖gap‖².

        The global step minimizes ½E + w² Σ ‖gap‖² (systems.py's soft terms beside
        V′ᵀLV′, which is ½E's part for fixed rotations: E counts every edge twice),
        so the energy whose gradient is 4 g, the one every line search and trust
        region compares, carries the penalty twice.
        """
        problem = self.problem
        if problem.options.constraints == "hard":
            return 0.0
        anchors = problem.soft_anchors
        gap = np.concatenate(
            [positions[anchors] - problem.rest[anchors], positions[problem.handles] - targets]
        )
        return 2.0 * problem.options.soft_weight**2 * float((gap**2).sum())
