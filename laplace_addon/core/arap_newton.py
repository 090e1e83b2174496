"""ARAP converged by truncated Newton–CG on the rotation-eliminated energy.

    E(V′) = min_R E(V′, R),   E(V′, R) = Σ_i Σ_j w_ij ‖e′_ij − R_i e_ij‖²   [Sorkine and Alexa 2007]

(arap_energy.py). With the loads q(R) of the local step's rotations, a quarter
of the gradient in the unknowns' displacement d is (envelope theorem)

    g = Q d − (load of the handles) − ½ q_u(R) + (L V)_u       (systems.py: ``residual``)

and a quarter of the Hessian applied to a direction δ (u, 3) is

    H δ = Q δ − ½ q_u(dR),   dR_i = R_i [ω_i]×,   ω_i = H_i⁻¹ vee(R_iᵀ dA_i − dA_iᵀ R_i),

(a quarter: E sums every edge twice, once in each end's cell, so its part for
fixed rotations is 2 V′ᵀLV′ + …, whose gradient is 4 (L V′ − b); Q is L on the
unknowns, with the soft penalty if any), where dA = A(δ) (the covariances are
linear in the positions) and
H_i = tr(B_i) I − (B_i + B_iᵀ)/2, B_i = R_iᵀ A_i: differentiating the local
step's optimality condition, R_iᵀ A_i symmetric, along R_i ← R_i exp([ω_i]×)
(rotations.py builds the same H_i for its own Newton step). A cell whose H_i
is not positive definite (a rotation the step cannot pin down: a collapsed or
inverted cell) keeps dR_i = 0; its rotation's curvature is left out, so the
product is that of an energy at least as convex, and the direction stays one of
descent.

Each iteration solves H p = −g by conjugate gradients preconditioned with the
factored Q (the global step's matrix: its first iterate is exactly the
local/global step), truncated after Steihaug [1983]: it stops on negative
curvature (returning what it has, or the preconditioned gradient if that was
the first direction) or once the residual has fallen by the constant forcing
term η = _FORCING (a linearly convergent inexact Newton method [Dembo,
Eisenstat and Steihaug 1982]; _FORCING says why not a superlinear choice).
Local/global ARAP, even with L-BFGS, needs ~κ iterations on the slow modes (a
long part bending, a free limb swinging), where the Hessian of E(·, R) with R
frozen (4Q) is far stiffer than the true one; CG needs ~√κ. The step is kept
when the full energy falls by a fraction of what the model predicts (a trust
region in the Q norm); a rejected one is first tried shorter along its own
direction (backtracking [Nocedal and Yuan 1998]), so E never increases and a
step's CG work is not lost to one poor prediction.

Stopping rule: the largest vertex move of an iteration, relative to the rest
bounding box's diagonal, at or below ``step_tolerance``, in a step whose inner
solve cut the residual by _VERIFIED_FORCING: a step solved only to _FORCING can
be short because CG has not yet reached a slow mode, so such a step is first
solved again that tightly; ``max_iterations`` caps the Newton iterations.

Inputs: ``ArapTerms`` (arap_energy.py), the factored ``ReducedSystem``
(systems.py), the unknowns' (u, 3) displacement and (9, cells) rotations to
start from, and an ``energy(displacement, rotations)`` that returns the local
step's rotations and the full energy at a displacement.

References: J. Nocedal and Y. Yuan, "Combining trust region and line search
techniques", Advances in Nonlinear Programming (1998); T. Steihaug, "The
conjugate gradient method and trust regions in large scale optimization", SIAM
J. Numer. Anal. 20 (1983); R. S. Dembo, S. C. Eisenstat and T. Steihaug,
"Inexact Newton methods", SIAM J. Numer. Anal. 19 (1982); S. C. Eisenstat and
H. F. Walker, "Choosing the forcing terms in an inexact Newton method", SIAM J.
Sci. Comput. 17 (1996).
"""

import dataclasses

import numpy as np

from . import lbfgs
from .inner import inner
from .pieces import named

# The trust region [Nocedal and Wright 2006, Algorithm 4.1]: a step is kept when
# the energy falls by more than this fraction of the model's prediction; the
# radius shrinks to a quarter of a poorly predicted step and doubles after a
# well predicted one that reached the boundary.
_ACCEPT_ABOVE = 1e-4
_SHRINK_BELOW, _SHRINK = 0.25, 0.25
_GROW_ABOVE, _GROW = 0.75, 2.0
# The first radius, in lengths of the local/global step √(gᵀQ⁻¹g) (a step that
# never raises E: the global step minimizes an upper bound of it). From one
# length the radius only doubles; four save the first two doublings, and a first
# step that fails is backtracked.
_FIRST_RADIUS = 4.0
# A rejected step is backtracked along [Nocedal and Yuan 1998] before the
# radius shrinks: at most this many shorter trials, each a local step with no
# new CG run. Where the energy is far from quadratic (igea's edit: a step at
# the radius raising the energy by 2–10× the decrease its model predicted)
# shrinking alone cut the radius 30-fold in two rejections and took six
# iterations to grow back, each time; and a rejected step of 100 CG iterations
# (the plane) was lost whole. Measured, cold converged solves one after another
# on 2 shared cores, Newton iterations and seconds before → after these two:
#     igea 99 → 74 (47.6 → 43.6 s), the plane 30 → 23 (9.6 → 8.5 s),
#     tube-50k 21 → 19 (7.7 → 6.3 s), tube-100k 32 → 25 (17.4 → 16.2 s),
#     the bar, the cactus, the cylinder, tube-20k: within noise (0.2–2 s).
_BACKTRACKS = 3
# A rejected step this short (relative to the displacement, in the Q norm) is rounding.
_ROUNDING = 1e-12
_MAX_CG_ITERATIONS = 100
# The relative residual at which an inner CG solve stops. Eisenstat and Walker's
# η = min(½, √(‖g‖/‖g₀‖)) tightens as the gradient falls, and here spends half
# of all CG iterations on the last three or four Newton steps (η down to 0.01,
# 40–50 CG iterations each at 10⁵ vertices) while the slow modes' error is still
# far above the step tolerance. A constant η converges linearly in the outer
# iteration, at a rate near η, and each inner solve stays short. Measured (the
# converged solve of bench/arap_convergence.py, one run each on 2 shared cores;
# seconds, and the distance from the 1000-iteration reference over the diagonal,
# at the same step tolerance 1e-5), Eisenstat–Walker against η = 0.2 · 0.3 · 0.4:
#     tube-20k    3.01 s, 2.3e-6   ·  2.45, 7.2e-6  ·  2.47, 7.3e-6  ·  2.43, 5.1e-6
#     tube-50k   12.04 s, 3.5e-6   · 11.07, 3.7e-6  · 11.45, 2.5e-6  ·  8.40, 1.6e-5
#     tube-100k  34.0 s,  5.3e-6   · 31.07, 5.2e-6  · 26.37, 7.2e-6  · 27.36, 6.0e-6
#     armadillo   8.48 s, 3.2e-6   ·  5.70, 3.7e-6  ·  6.04, 2.9e-6  ·  6.58, 2.2e-6
# (η = 0.5: tube-100k 20.5 s but 9.9e-5 from the reference; its loose steps
# meet the step tolerance before the slow modes have.)
_FORCING = 0.3
# The relative residual of the inner solve that decides convergence (the
# stopping rule above), and its cap of CG iterations. With _FORCING alone a step
# can be short while a slow mode is still untouched: cold solves stopped at a
# step rule of 1e-4 0.74% of the diagonal from the minimum (the Botsch–Sorkine
# plane, 11 Newton iterations), 0.09% (the dinosaur, its top turned 45°) and
# 0.05% (the koala). Verified at 0.1 the same rule lands within 1e-5 of a solve
# to 1e-8 on every case measured but the bar (whose flat twist both rules leave
# 3e-4 away), at about the CG iterations the unverified rule needed at 1e-5
# (cold solves of bench/interactive_shape.py's poses and bench/meshes.scan's
# turned tops: the plane 415 against 352, the dinosaur 125 against 128, the koala
# 137 against 133, the bar 28 against 28, tube-50k 170 against 171); verified at
# 0.01 the last solve alone took 70–100 iterations.
_VERIFIED_FORCING = 0.1
_VERIFIED_CG_CAP = 3  # times an inner solve's cap
# Curvature pairs of one CG run kept to precondition the next. More buy no
# fewer CG iterations (tube-20k, tube-100k, the armadillo: 113, 334 and 147
# with 10 pairs against 113, 336 and 144 with 40), and each costs the
# preconditioner's loops ~1.6 ms per CG iteration at 100k (40: 65 ms, nearly
# four back-substitutions).
_PAIRS = 10
# The pieces' sizes (pieces.py), so that none takes more than a few ms at 10⁵
# vertices (bench/refinement.py): cells per block of a linearization or a
# Hessian product (the preconditioner's loops: lbfgs.PAIRS_PER_PIECE).
_CELLS = 16384


# A cell's H_i counts as positive definite when its leading minors exceed this
# fraction of the matching power of tr(B_i) (scale-free).
_DEFINITE = 1e-8


@dataclasses.dataclass
class NewtonResult:
    """What ``converge`` did.

    displacement : (u, 3) float64, rotations : (9, cells) float64 at the result
    energy : float, history : list of float, the energy before and after each iteration
    iterations : int, Newton iterations; cg_iterations : int, Hessian products in all
    backtracks : int, shorter trials of rejected steps (``_BACKTRACKS``)
    last_step : float, the last iteration's largest vertex move relative to the diagonal
    converged : bool, whether that move reached the step tolerance
    """

    displacement: np.ndarray
    rotations: np.ndarray
    energy: float
    history: list
    iterations: int
    cg_iterations: int
    last_step: float
    converged: bool
    backtracks: int = 0


class ReducedHessian:
    """A quarter of the Hessian of E(V′) = min_R E(V′, R) in the unknowns, as a product.

    Parameters
    ----------
    terms : ArapTerms
    matrix : (u, u) sparse, the global step's Q_uu (with the soft penalty, if any)
    unknown : (u,) int64, vertex_count : int
    """

    def __init__(self, terms, matrix, unknown, vertex_count):
        self.terms = terms
        self.matrix = matrix
        self.unknown = unknown
        self._scattered = np.zeros((vertex_count, 3))
        self._unknown_count = len(unknown)

    def at_pieces(self, positions, rotations):
        """Linearize at `positions` (n, 3) and their local step's `rotations` (9, cells).

        A generator (pieces.py): it yields "covariances" after the covariances
        (a sparse product) and "cells" after each block of ``_CELLS`` cells'
        H_i⁻¹.
        """
        self.rotations = rotations
        covariances = self.terms.covariances(positions)
        yield "covariances"
        self._inverse = np.empty((6, rotations.shape[1]))
        for block in _cell_blocks(rotations.shape[1]):
            self._inverse[:, block] = _inverse_rotation_hessians(
                rotations[:, block], covariances[:, block]
            )
            yield "cells"

    def apply_pieces(self, direction):
        """H δ for a (u, 3) direction δ of the unknowns: a generator returning (u, 3).

        It yields (pieces.py) "covariances" after dA = A(δ), "cells" after each
        block of ``_CELLS`` cells' dR_i, and "loads" after the product.
        """
        self._scattered[self.unknown] = direction
        change = self.terms.covariances(self._scattered)
        yield "covariances"
        turns = np.empty_like(self.rotations)
        for block in _cell_blocks(self.rotations.shape[1]):
            turns[:, block] = _rotation_changes(
                self.rotations[:, block], change[:, block], self._inverse[:, block]
            )
            yield "cells"
        loads = self.terms.loads(turns)
        product = self.matrix @ direction - 0.5 * loads[: self._unknown_count]
        yield "loads"
        return product


def _cell_blocks(cell_count):
    """Slices of ``_CELLS`` consecutive cells covering `cell_count`."""
    return [slice(start, start + _CELLS) for start in range(0, cell_count, _CELLS)]


def _inverse_rotation_hessians(rotations, covariances):
    """H_i⁻¹'s six distinct entries (6, c), zero where H_i is not positive definite.

    H_i = tr(B_i) I − sym(B_i), B_i = R_iᵀ A_i, for component-major (9, c)
    rotations and covariances.
    """
    b = _transposed_product(rotations, covariances)
    trace = b[0] + b[4] + b[8]
    # H = tr(B) I − sym(B), its six distinct entries.
    h00, h11, h22 = trace - b[0], trace - b[4], trace - b[8]
    h01, h02, h12 = -0.5 * (b[1] + b[3]), -0.5 * (b[2] + b[6]), -0.5 * (b[5] + b[7])
    c00 = h11 * h22 - h12 * h12
    c01 = h02 * h12 - h01 * h22
    c02 = h01 * h12 - h02 * h11
    c11 = h00 * h22 - h02 * h02
    c12 = h01 * h02 - h00 * h12
    c22 = h00 * h11 - h01 * h01
    determinant = h00 * c00 + h01 * c01 + h02 * c02
    scale = np.abs(trace)
    definite = (
        (h00 > _DEFINITE * scale)
        & (h00 * h11 - h01 * h01 > _DEFINITE * scale**2)
        & (determinant > _DEFINITE * scale**3)
    )
    inverse_scale = np.where(definite, 1.0 / np.where(definite, determinant, 1.0), 0.0)
    return np.stack([c00, c01, c02, c11, c12, c22]) * inverse_scale


def _rotation_changes(rotations, change, inverse):
    """dR_i = R_i [ω_i]×, ω_i = H_i⁻¹ vee(R_iᵀ dA_i − dA_iᵀ R_i): (9, c).

    For component-major (9, c) rotations and covariance changes dA, and the
    (6, c) entries of H_i⁻¹ (``_inverse_rotation_hessians``).
    """
    # vee(M − Mᵀ) of M = RᵀdA: from its six off-diagonal entries only.
    g0 = _transposed_entry(rotations, change, 2, 1) - _transposed_entry(rotations, change, 1, 2)
    g1 = _transposed_entry(rotations, change, 0, 2) - _transposed_entry(rotations, change, 2, 0)
    g2 = _transposed_entry(rotations, change, 1, 0) - _transposed_entry(rotations, change, 0, 1)
    i00, i01, i02, i11, i12, i22 = inverse
    w0 = i00 * g0 + i01 * g1 + i02 * g2
    w1 = i01 * g0 + i11 * g1 + i12 * g2
    w2 = i02 * g0 + i12 * g1 + i22 * g2
    return _times_cross(rotations, w0, w1, w2)


def _transposed_product(r, a):
    """Rᵀ A for component-major (9, c) R and A: (9, c), entry (a, b) = Σ_k R_ka A_kb."""
    out = np.empty_like(a)
    for row in range(3):
        for column in range(3):
            out[3 * row + column] = (
                r[row] * a[column] + r[3 + row] * a[3 + column] + r[6 + row] * a[6 + column]
            )
    return out


def _transposed_entry(r, a, row, column):
    """Entry (row, column) of Rᵀ A for component-major (9, c) R and A: (c,)."""
    return r[row] * a[column] + r[3 + row] * a[3 + column] + r[6 + row] * a[6 + column]


def _times_cross(r, w0, w1, w2):
    """R [ω]× for component-major (9, c) R and ω's components (c,) each: (9, c)."""
    out = np.empty_like(r)
    for row in range(3):
        r0, r1, r2 = r[3 * row], r[3 * row + 1], r[3 * row + 2]
        # [ω]× = [[0, −w2, w1], [w2, 0, −w0], [−w1, w0, 0]]
        out[3 * row] = r1 * w2 - r2 * w1
        out[3 * row + 1] = r2 * w0 - r0 * w2
        out[3 * row + 2] = r0 * w1 - r1 * w0
    return out


def steihaug_cg_pieces(
    apply, precondition, gradient, radius, tolerance, max_iterations, pairs=None
):
    """Approximately minimize gᵀp + ½ pᵀHp over ‖p‖_M ≤ radius by preconditioned CG.

    Steihaug–Toint: CG on H p = −g preconditioned by M⁻¹, stopped when the
    residual has fallen by `tolerance` in the M⁻¹ norm, or where an iterate
    would leave the trust region or meet negative curvature (then at the
    boundary along the current direction). With M the matrix the
    preconditioner inverts, M·(M⁻¹r) = r, so the M-norms need no product with M
    beyond the start's.

    Parameters
    ----------
    apply : (u, 3) → generator returning (u, 3), the product with H in pieces (pieces.py)
    precondition : (u, 3) → generator returning (u, 3), M⁻¹ (SPD) in pieces
    gradient : (u, 3) float64, g
    radius : float > 0, the trust region's radius in the M norm
    tolerance : float, the relative residual at which CG stops inside the region
    max_iterations : int ≥ 1
    pairs : optional list, gets each direction d with positive curvature and H d

    A generator: it yields the names of the pieces of each product with H
    ("hessian product: …") and each preconditioner solve ("preconditioner: …"),
    so that a caller can spread it over time; its return value
    (``StopIteration.value``) is

    step : (u, 3) float64, p
    predicted : float, gᵀp + ½ pᵀHp (< 0 unless g = 0)
    interior : bool, whether CG stopped inside the region on its residual
    iterations : int, products with H taken
    length : float, ‖p‖_M
    """
    step = np.zeros_like(gradient)
    step_m = np.zeros_like(gradient)  # M p
    residual = gradient.copy()  # g + H p
    preconditioned = yield from named("preconditioner", precondition(residual))
    direction = -preconditioned
    direction_m = -residual  # M d, since M M⁻¹ r = r
    product = inner(residual, preconditioned)
    target = tolerance**2 * product
    iterations = 0
    while iterations < max_iterations:
        curved = yield from named("hessian product", apply(direction))
        iterations += 1
        curvature = inner(direction, curved)
        if curvature > 0 and pairs is not None:
            pairs.append((direction, curved))
        if curvature > 0:
            alpha = product / curvature
            inside = inner(step + alpha * direction, step_m + alpha * direction_m) < radius**2
        if curvature <= 0 or not inside:
            # To the boundary: ‖p + τ d‖_M = radius, τ ≥ 0, as τ² + 2βτ + γ = 0 divided
            # by ‖d‖²_M first, so that no square of a squared length is formed.
            a = inner(direction, direction_m)
            beta = inner(step, direction_m) / a
            gamma = (inner(step, step_m) - radius**2) / a
            tau = -beta + np.sqrt(max(beta * beta - gamma, 0.0))
            step += tau * direction
            residual += tau * curved
            return step, 0.5 * inner(gradient + residual, step), False, iterations, radius
        step += alpha * direction
        step_m += alpha * direction_m
        residual += alpha * curved
        preconditioned = yield from named("preconditioner", precondition(residual))
        previous, product = product, inner(residual, preconditioned)
        if product <= target:
            break
        beta = product / previous
        direction = beta * direction - preconditioned
        direction_m = beta * direction_m - residual
    length = np.sqrt(max(inner(step, step_m), 0.0))
    return step, 0.5 * inner(gradient + residual, step), True, iterations, length


def converging(
    hessian,
    precondition,
    gradient_at,
    energy_at,
    displacement,
    rotations,
    energy,
    positions_of,
    diagonal,
    step_tolerance,
    max_iterations,
    max_cg_iterations=_MAX_CG_ITERATIONS,
    accepted=None,
):
    """Trust-region Newton–CG iterations from (displacement, rotations) to the step tolerance.

    Parameters
    ----------
    hessian : ReducedHessian
    precondition : (u, 3) → (u, 3), Q⁻¹ (the factored global step)
    gradient_at : (displacement, rotations) → generator (pieces.py) returning the
        (u, 3) quarter gradient g
    energy_at : (displacement, rotations) → generator (pieces.py) returning
        (rotations, energy), the local step there in pieces (warm-started from the
        given rotations)
    displacement : (u, 3), rotations : (9, cells), energy : float, the start
    positions_of : (u, 3) displacement → (n, 3) positions
    diagonal : float, the rest bounding box's diagonal
    step_tolerance : float ≥ 0, max_iterations : int ≥ 0 (trial steps, kept or not)
    max_cg_iterations : int, the cap of one inner solve
    accepted : optional ((u, 3) displacement, energy) → None, called with each iterate
        kept (a lower energy): a caller showing the solve's progress; the array is not
        reused

    A generator (pieces.py), resumable between pieces of bounded cost: it
    yields the piece's name after each and returns (``StopIteration.value``)
    the ``NewtonResult``. A piece is a sparse product over all cells
    (covariances, loads) or the gradient's residual, a block of ``_CELLS``
    cells of a linearization or a Hessian product, a back-substitution,
    ``lbfgs.PAIRS_PER_PIECE`` curvature pairs of a preconditioner's two loops or of
    its update, or a block of the trial step's local step (energy_at's pieces);
    at n vertices none costs more than O(n), and the blocks a bounded amount
    each. Nothing it holds is shared with another run, so dropping it midway
    cancels it.
    """
    history = [energy]
    radius = None
    iterations = cg_iterations = backtracks = 0
    last_step, converged = np.inf, False
    gradient = None
    preconditioner = lbfgs.Lbfgs(0, precondition).product_pieces
    verifying = False  # the next inner solve is to _VERIFIED_FORCING
    while iterations < max_iterations:
        if gradient is None:
            gradient = yield from named("gradient", gradient_at(displacement, rotations))
            norm = np.sqrt(inner(gradient, gradient))
            yield "gradient: residual"
            linearization = hessian.at_pieces(positions_of(displacement), rotations)
            yield from named("linearization", linearization)
        if norm == 0.0:
            last_step, converged = 0.0, True
            break
        if radius is None:
            # The local/global step's length in the Q norm, √(gᵀQ⁻¹g), scales the
            # first trust region.
            preconditioned = yield from named("preconditioner", preconditioner(gradient))
            radius = _FIRST_RADIUS * np.sqrt(inner(gradient, preconditioned))
        pairs = []
        verified = verifying
        cg = steihaug_cg_pieces(
            hessian.apply_pieces,
            preconditioner,
            gradient,
            radius,
            _VERIFIED_FORCING if verified else _FORCING,
            _VERIFIED_CG_CAP * max_cg_iterations if verified else max_cg_iterations,
            pairs,
        )
        step, predicted, interior, taken, step_norm = yield from cg
        cg_iterations += taken
        # The next CG runs preconditioned by Q⁻¹ updated with this run's curvature
        # pairs (d, H d) [Morales and Nocedal 2000]: they span the slow modes CG
        # had to find, so the next Newton step need not find them again.
        update = lbfgs.Lbfgs(_PAIRS, precondition)
        kept = pairs[:: max(1, len(pairs) // _PAIRS)][-_PAIRS:]
        for count, (direction, curved) in enumerate(kept, 1):
            update.update(direction, curved)
            if count % lbfgs.PAIRS_PER_PIECE == 0 or count == len(kept):
                yield "preconditioner update"
        preconditioner = update.product_pieces
        iterations += 1
        trial = energy_at(displacement + step, rotations)
        candidate_rotations, candidate_energy = yield from named("trial step", trial)
        # E's gradient and Hessian are 4g and 4H: the model predicts 4·predicted.
        ratio = (candidate_energy - energy) / (4.0 * predicted) if predicted < 0 else -1.0
        largest_move = float(np.sqrt((step**2).sum(axis=1).max()) / diagonal)
        if ratio <= _ACCEPT_ABOVE:
            # Rejected. The energy is smooth: a step this short that its quadratic
            # model predicts this badly meets rounding, not curvature.
            negligible = step_norm <= _ROUNDING * (np.sqrt(inner(displacement, displacement)) + 1)
            if negligible or (verified and largest_move <= step_tolerance):
                last_step, converged = largest_move, True
                break
            # Retried at a smaller radius: verified if this short. A step kept
            # shorter instead is a boundary step, which verifies nothing (below).
            verifying = largest_move <= step_tolerance
            shortened, share = False, 1.0
            if predicted < 0:
                start = (displacement, rotations, energy)
                shorter = _backtracking(
                    energy_at, start, gradient, step, predicted, candidate_energy
                )
                shortened, share, candidate_rotations, candidate_energy, tried = yield from shorter
                backtracks += tried
            if not shortened:
                radius = _SHRINK * share * step_norm
                continue
            # Kept shorter: the radius becomes the length the energy accepted.
            step, step_norm, interior = share * step, share * step_norm, False
            radius = step_norm
            largest_move *= share
        elif ratio < _SHRINK_BELOW:
            radius = _SHRINK * step_norm
        elif ratio > _GROW_ABOVE and not interior:
            radius = _GROW * radius
        last_step = largest_move
        displacement, rotations = displacement + step, candidate_rotations
        energy = candidate_energy
        history.append(energy)
        if accepted is not None:
            accepted(displacement, energy)
        gradient = None
        if interior and last_step <= step_tolerance:
            if verified:
                converged = True
                break
            verifying = True
        else:
            verifying = False
    return NewtonResult(
        displacement,
        rotations,
        energy,
        history,
        iterations,
        cg_iterations,
        last_step,
        converged,
        backtracks,
    )


def _backtracking(energy_at, start, gradient, step, predicted, trial_energy):
    """Shorter trials along a rejected trust-region step p: a generator of pieces.

    Each share τ of p minimizes the quadratic through E(0), E's slope 4gᵀp and
    the last trial's energy, kept within [0.1, 0.5] of the last share; τp is
    accepted once the energy falls by more than _ACCEPT_ABOVE of the model's
    prediction for it, 4(τ gᵀp + ½ τ² pᵀHp).

    Parameters
    ----------
    energy_at : as ``converging``'s
    start : (displacement, rotations, energy), where p starts
    gradient, step : (u, 3) float64, g and p
    predicted : float < 0, gᵀp + ½ pᵀHp
    trial_energy : float, E at the full step, which was rejected

    Returns (``StopIteration.value``) (accepted, share, rotations, energy, trials):
    whether a share was accepted, the last share tried, the local step's
    rotations and the energy there if accepted (else None), and the trials taken.
    """
    displacement, rotations, energy = start
    slope = inner(gradient, step)
    curvature = 2.0 * (predicted - slope)  # pᵀHp
    share = 1.0
    for trials in range(1, _BACKTRACKS + 1):
        rise = trial_energy - energy - 4.0 * slope * share
        guess = -2.0 * slope * share**2 / rise if rise > 0 else 0.5 * share
        share = min(max(guess, 0.1 * share), 0.5 * share)
        trial = energy_at(displacement + share * step, rotations)
        trial_rotations, trial_energy = yield from named("trial step", trial)
        model = 4.0 * share * (slope + 0.5 * share * curvature)
        if model < 0 and (trial_energy - energy) / model > _ACCEPT_ABOVE:
            return True, share, trial_rotations, trial_energy, trials
    return False, share, None, None, _BACKTRACKS
