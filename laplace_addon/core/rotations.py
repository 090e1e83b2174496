"""Closest rotations to a batch of 3×3 matrices, and the rotation-vector maps.

    R_i = argmax_{R ∈ SO(3)} tr(Rᵀ A_i)         (the rotation of A_i's polar decomposition)

ARAP's local step [Sorkine and Alexa 2007, §3] needs this for every vertex and
every iteration, with A_i = Σ_j w_ij e'_ij e_ijᵀ. A batched SVD does it exactly
but slowly; here each rotation is refined from a warm start (the previous
iteration's R_i) by Newton's method on SO(3). With R ← R exp([ω]×) and
B = Rᵀ A, the objective is, to second order,

    tr(Rᵀ A) + g·ω − ½ ωᵀ H ω,   g = vee(B − Bᵀ),   H = tr(B) I − (B + Bᵀ)/2,

so ω = H⁻¹ g. H is positive definite near the maximum whenever A has rank ≥ 2
(flat 1-rings included), where the iteration converges quadratically: one or
two steps from a warm start. Away from it (H not positive definite) the step
falls back to ω = g / |tr B|, the iteration of [Müller, Bender, Chentanez and
Macklin 2016]. The step is applied through the Cayley map instead of exp,

    R ← R cay(ω/2),   cay(u) = I + 2 ([u]× + [u]×²) / (1 + |u|²),

which agrees with exp([ω]×) to second order (so Newton stays quadratic), is an
exact rotation for every ω, and needs no trigonometry. Either way every
iterate is a proper rotation, never a reflection. A result worse than its
warm start, or still moving after the step budget (rank-1 A, a far cold
start), or stopped at a critical point that is no maximum (H not positive
definite there: the identity is one for a half turn), is finished by the exact SVD,
U diag(1, 1, det(UVᵀ)) Vᵀ [Umeyama 1991], so the local step stays a true
minimizer and the ARAP energy never increases.
"""

import numpy as np

from .pieces import finished

# Newton converges quadratically: after a step shorter than 1e-5 rad the error is
# of order 1e-10 rad, so no further step is taken. Warm-started late ARAP
# iterations then need a single step; at the converged fixed point the step
# vanishes and the rotations are exact.
_STEP_TOLERANCE = 1e-5
_MAX_STEPS = 12
# Columns per block: a step's temporaries (about 100 rows of _BLOCK float64) fit in L2.
_BLOCK = 8192


def rotation_from_vector(vectors):
    """Rodrigues: (n, 3) rotation vectors ω (axis × angle) → (n, 3, 3) rotations exp([ω]×).

    exp([ω]×) = cos θ I + (sin θ / θ) [ω]× + ((1 − cos θ) / θ²) ω ωᵀ, θ = |ω|.
    """
    angle = np.linalg.norm(vectors, axis=1)
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    # Taylor limits near θ = 0 keep the three coefficients accurate to rounding.
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c = np.where(small, 1.0 - angle**2 / 2.0, np.cos(safe))
    x, y, z = (vectors * a[:, None]).T
    result = b[:, None, None] * vectors[:, :, None] * vectors[:, None, :]
    result[:, 0, 0] += c
    result[:, 1, 1] += c
    result[:, 2, 2] += c
    result[:, 0, 1] -= z
    result[:, 1, 0] += z
    result[:, 0, 2] += y
    result[:, 2, 0] -= y
    result[:, 1, 2] -= x
    result[:, 2, 1] += x
    return result


def vector_from_rotation(rotations):
    """(n, 3, 3) rotations → (n, 3) rotation vectors with angle in [0, π], via quaternions.

    Shepperd's choice of the largest quaternion component keeps it stable at
    every angle, π included.
    """
    m = rotations
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    candidates = np.stack([trace, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    pick = candidates.argmax(axis=1)
    q = np.empty((len(m), 4))
    for case in range(4):
        rows = pick == case
        r = m[rows]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + trace[rows])
            q[rows] = np.stack(
                [0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                 (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)  # fmt: skip
        else:
            i = case - 1
            j, k = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(np.maximum(1.0 + r[:, i, i] - r[:, j, j] - r[:, k, k], 1e-300))
            part = np.empty((rows.sum(), 4))
            part[:, 0] = (r[:, k, j] - r[:, j, k]) / s
            part[:, 1 + i] = 0.25 * s
            part[:, 1 + j] = (r[:, j, i] + r[:, i, j]) / s
            part[:, 1 + k] = (r[:, k, i] + r[:, i, k]) / s
            q[rows] = part
    q[q[:, 0] < 0] *= -1.0
    sine = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(sine, q[:, 0])
    scale = np.where(sine > 1e-12, angle / np.where(sine > 1e-12, sine, 1.0), 2.0)
    return q[:, 1:] * scale[:, None]


def exact_closest_rotations(matrices):
    """argmax tr(Rᵀ A) by SVD, reflection-safe: (n, 3, 3) → (n, 3, 3)."""
    u, _, vt = np.linalg.svd(matrices)
    rotations = u @ vt
    reflected = np.linalg.det(rotations) < 0
    if reflected.any():
        u_fixed = u[reflected].copy()
        u_fixed[:, :, 2] *= -1.0
        rotations[reflected] = u_fixed @ vt[reflected]
    return rotations


def _newton_update(r, a):
    """One Newton step for component-major rotations r and matrices a, both (9, p).

    Returns the updated rotations (9, p), the squared step lengths |ω|² (p,),
    whether H was positive definite (p,) — a negligible step where it was not
    means a critical point that is no maximum (for example the identity for a
    matrix that is a half turn), not convergence — and tr(Rᵀ A) before the step.
    Everything is written out on the nine components, so numpy makes no 3×3
    temporaries and every operation streams over contiguous rows (the two
    matrix products are einsums over the (3, 3, p) views of them); the three
    stages are functions of their own so that each one's temporaries are freed
    (and their memory, still in cache, reused) before the next.
    """
    u, positive, trace = _cayley_parameter(r, a)
    e, squared = _cayley(*u)
    return _times(r, e), 4.0 * squared, positive, trace


def _cayley_parameter(r, a):
    """u = ω / 2 of the Newton step (three (p,) rows), H positive definite, tr B."""
    # B = Rᵀ A, B_ik = Σ_j R_ji A_jk, component 3i + k (one einsum loop: a third
    # of the time of the 45 whole-row operations it replaces).
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = np.einsum(
        "jin,jkn->ikn", r.reshape(3, 3, -1), a.reshape(3, 3, -1)
    ).reshape(9, -1)
    g0, g1, g2 = b21 - b12, b02 - b20, b10 - b01
    h00, h11, h22 = b11 + b22, b00 + b22, b00 + b11
    h01, h02, h12 = -0.5 * (b01 + b10), -0.5 * (b02 + b20), -0.5 * (b12 + b21)
    c00, c11, c22 = h11 * h22 - h12 * h12, h00 * h22 - h02 * h02, h00 * h11 - h01 * h01
    c01, c02, c12 = h02 * h12 - h01 * h22, h01 * h12 - h02 * h11, h01 * h02 - h00 * h12
    determinant = h00 * c00 + h01 * c01 + h02 * c02
    trace = b00 + b11 + b22
    magnitude = np.abs(trace)
    # Sylvester's criterion: H is positive definite iff its leading minors are.
    positive = (h00 > 0) & (c22 > 0) & (determinant > 1e-12 * magnitude * magnitude * magnitude)
    inverse = np.divide(0.5, determinant, out=np.zeros_like(determinant), where=positive)
    u0 = (c00 * g0 + c01 * g1 + c02 * g2) * inverse
    u1 = (c01 * g0 + c11 * g1 + c12 * g2) * inverse
    u2 = (c02 * g0 + c12 * g1 + c22 * g2) * inverse
    if not positive.all():
        # Müller et al.'s ω = g / |tr B|, with |tr B| floored at ‖B‖_F ≥ |g| / 2: at
        # tr B = 0 (a half turn from the identity, a mirrored planar cell) a
        # rounding-sized g would otherwise give a step of 1e280 and overflow. The
        # step stays at most a right angle; at a saddle it is negligible and the
        # SVD finishes the matrix (``_refine_block``).
        frobenius = np.sqrt(
            b00 * b00 + b01 * b01 + b02 * b02 + b10 * b10 + b11 * b11
            + b12 * b12 + b20 * b20 + b21 * b21 + b22 * b22
        )  # fmt: skip
        floor = np.maximum(magnitude, frobenius)
        fallback = np.divide(0.5, floor, out=np.zeros_like(floor), where=~positive & (floor > 0))
        u0 += g0 * fallback
        u1 += g1 * fallback
        u2 += g2 * fallback
    return (u0, u1, u2), positive, trace


def _cayley(u0, u1, u2):
    """E = cay(u) = I + f ([u]× + [u]×²), f = 2 / (1 + |u|²), as (9, p) rows; and |u|²."""
    # [u]×² = u uᵀ − |u|² I
    squared = u0 * u0 + u1 * u1 + u2 * u2
    f = 2.0 / (1.0 + squared)
    diagonal = 1.0 - f * squared
    p0, p1, p2 = f * u0, f * u1, f * u2
    q01, q02, q12 = p0 * u1, p0 * u2, p1 * u2
    e = np.empty((9, len(u0)))
    e[0], e[1], e[2] = diagonal + p0 * u0, q01 - p2, q02 + p1
    e[3], e[4], e[5] = q01 + p2, diagonal + p1 * u1, q12 - p0
    e[6], e[7], e[8] = q02 - p1, q12 + p0, diagonal + p2 * u2
    return e, squared


def _times(r, e):
    """R E for component-major r and e, both (9, p)."""
    return np.einsum("ijn,jkn->ikn", r.reshape(3, 3, -1), e.reshape(3, 3, -1)).reshape(9, -1)


def _refine_block(a, r, max_steps, step_tolerance):
    """``refine_rotations`` on one block of columns; r (9, p) is updated in place.

    Returns the block's pending columns (int64).
    """
    pending = np.arange(a.shape[1])
    stalled = []
    for step in range(max_steps):
        if step == 0:
            r[:], squared, positive, start_objective = _newton_update(r, a)
        elif 2 * len(pending) > a.shape[1]:
            # Most columns still move: stepping the whole block (the settled ones
            # only refine further) is cheaper than gathering and scattering them.
            r[:], squared, positive, _ = _newton_update(r, a)
            squared, positive = squared[pending], positive[pending]
        else:
            r[:, pending], squared, positive, _ = _newton_update(r[:, pending], a[:, pending])
        moving = squared > step_tolerance**2
        stalled.append(pending[~moving & ~positive])
        pending = pending[moving]
        if len(pending) == 0:
            break
    scale = np.sqrt(np.einsum("kn,kn->n", a, a))
    objective = np.einsum("kn,kn->n", r, a)
    worse = np.flatnonzero(objective < start_objective - 1e-12 * scale)
    if len(worse):
        r[:, worse] = to_components(exact_closest_rotations(from_components(a[:, worse])))
    stalled = np.setdiff1d(np.concatenate(stalled), worse)
    if len(stalled):
        # Only where the SVD does better: a rank-1 A has a whole circle of best
        # rotations, and the one already held (the identity at rest) is kept.
        exact = to_components(exact_closest_rotations(from_components(a[:, stalled])))
        gain = np.einsum("kn,kn->n", exact, a[:, stalled]) - objective[stalled]
        better = gain > 1e-12 * scale[stalled]
        r[:, stalled[better]] = exact[:, better]
    return pending


def refine_rotations(matrices, rotations, max_steps=_MAX_STEPS, step_tolerance=_STEP_TOLERANCE):
    """Newton steps on tr(Rᵀ A_i) from `rotations`, in place, never ending worse than them.

    Component-major: row 3a + b of a (9, n) array holds entry (a, b) of all n
    matrices. The columns are taken in blocks of ``_BLOCK`` so that the step's
    hundred-odd temporaries stay in cache (about three times faster than
    whole-array passes at 10⁵ matrices), and the blocks are a generator's
    pieces, so that a caller can spread them over time.

    Parameters
    ----------
    matrices : (9, n) float64, A_i component-major
    rotations : (9, n) float64 C-contiguous proper rotations to start from,
        component-major; updated in place to proper rotations with
        tr(Rᵀ A_i) ≥ tr(startᵀ A_i)
    max_steps : int, Newton steps at most (fewer once every step is negligible)
    step_tolerance : float, rad: a matrix is done after a step shorter than this

    Yields
    ------
    pending : (p,) int64, after each block: its matrices still moving when the
        budget ran out (indices into all n)
    """
    for start in range(0, matrices.shape[1], _BLOCK):
        block = slice(start, start + _BLOCK)
        moving = _refine_block(matrices[:, block], rotations[:, block], max_steps, step_tolerance)
        yield start + moving


def closest_rotation_components(matrices, initial=None, step_tolerance=_STEP_TOLERANCE):
    """argmax_{R ∈ SO(3)} tr(Rᵀ A_i) for component-major (9, n) A_i, to rounding.

    Parameters
    ----------
    matrices : (9, n) float64, A_i component-major (see ``refine_rotations``)
    initial : (9, n) float64 rotations to start from (the identity if None)
    step_tolerance : float, rad, see ``refine_rotations``; the error left is of
        order its square

    Returns
    -------
    rotations : (9, n) float64, proper rotations (det = +1), component-major
    """
    return finished(closest_rotation_pieces(matrices, initial, step_tolerance))


def closest_rotation_pieces(matrices, initial=None, step_tolerance=_STEP_TOLERANCE):
    """``closest_rotation_components`` in pieces (pieces.py), one per block of ``_BLOCK`` columns.

    A generator: it yields "rotations" after each block (at most ``_MAX_STEPS``
    Newton steps on ``_BLOCK`` matrices: a bounded cost) and returns the (9, n)
    rotations; the SVDs of the matrices still moving after the step budget (few:
    a rank-1 A, a far cold start) come after the last block.
    """
    if initial is None:
        initial = np.repeat(np.eye(3).reshape(9, 1), matrices.shape[1], axis=1)
    # R depends on A_i's direction only: each is scaled to a largest entry of 1, so
    # that the Newton step's cubic terms neither overflow nor underflow whatever
    # the motion's size.
    largest = np.abs(matrices).max(axis=0)
    matrices = matrices / np.where(largest > 0, largest, 1.0)
    rotations = np.array(initial, dtype=np.float64, order="C")
    pending = []
    for moving in refine_rotations(matrices, rotations, step_tolerance=step_tolerance):
        pending.append(moving)
        yield "rotations"
    pending = np.concatenate(pending) if pending else np.empty(0, dtype=np.int64)
    if len(pending):
        rotations[:, pending] = to_components(
            exact_closest_rotations(from_components(matrices[:, pending]))
        )
    return rotations


def closest_rotations(matrices, initial=None):
    """argmax_{R ∈ SO(3)} tr(Rᵀ A_i) for each A_i, to rounding.

    Parameters
    ----------
    matrices : (n, 3, 3) float64, A_i
    initial : (n, 3, 3) float64 rotations to start from (the identity if None)

    Returns
    -------
    rotations : (n, 3, 3) float64, proper rotations (det = +1)
    """
    start = None if initial is None else to_components(initial)
    return from_components(closest_rotation_components(to_components(matrices), start))


def to_components(matrices):
    """(n, 3, 3) → (9, n) component-major, contiguous."""
    return np.ascontiguousarray(matrices.reshape(len(matrices), 9).T)


def from_components(components):
    """(9, n) component-major → (n, 3, 3), contiguous."""
    return np.ascontiguousarray(components.T).reshape(-1, 3, 3)
