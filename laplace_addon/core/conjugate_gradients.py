"""Block preconditioned conjugate gradients: Q X = B for an SPD Q and k right-hand sides.

    X = block_pcg(apply, precondition, B)

Q is given only by its product ``apply`` and the preconditioner M ≈ Q⁻¹ (SPD) by
``precondition``, so Q never has to be formed. The k columns share one Krylov
space, K_j(M Q, M R₀) of dimension up to j·k, instead of running k independent
CGs [block CG: O'Leary 1980]: each column converges in fewer iterations at the
same cost per iteration (one product with Q and one with M for the whole
block). For k = 1 it is the preconditioned CG of Hestenes and Stiefel [1952].

The search block P is kept Q-orthonormal (PᵀQP = I), which makes the step and
the conjugation one product each:

    R = B − Q X₀,  P = M R
    repeat
        P ← P W  with  PᵀQP = I          (W from the eigendecomposition of PᵀQP)
        X += P (PᵀR),  R −= (QP)(PᵀR)     (the Q-orthogonal projection of the error)
        stop once ‖R_j‖ ≤ tolerance · ‖B_j‖ for every column j
        Z = M R,  P = Z − P ((QP)ᵀZ)      (Q-orthogonal to the previous block)

As columns converge their residuals become nearly dependent and PᵀQP
singular, where plain block CG breaks down; the eigendecomposition drops the
directions whose Q-norm has fallen to rounding instead [as the breakdown-free
block CG of Ji and Li 2017 drops them by a rank-revealing factorization], so
the block shrinks rather than dividing by noise. A dropped direction is not
lost: its residual component comes back through M R at the next iteration.

The columns of B are scaled to unit norm first, so that the eigenvalue cutoff
compares directions of comparable columns, and each column stops at its own
relative residual. A zero column has the zero solution.

References: M. R. Hestenes and E. Stiefel, "Methods of conjugate gradients for
solving linear systems", J. Res. Nat. Bur. Standards 49 (1952); D. P. O'Leary,
"The block conjugate gradient algorithm and related methods", Linear Algebra
Appl. 29 (1980); H. Ji and Y. Li, "A breakdown-free block conjugate gradient
method", BIT Numer. Math. 57 (2017).
"""

import numpy as np

# Directions of the search block whose squared Q-norm is below this fraction of
# the largest are rounding: a product with Q has relative error ~ k·ε.
_DROP = 1e-14
# Iterations without halving the worst residual that count as stagnation.
_STAGNATION_WINDOW = 50


def block_pcg(
    apply,
    precondition,
    rhs,
    initial=None,
    tolerance=1e-12,
    max_iterations=1000,
    attainable=None,
):
    """Solve Q X = B by block preconditioned CG; see the module docstring.

    Parameters
    ----------
    apply : callable, (n, j) float64 → (n, j) float64, the product with the SPD Q
    precondition : callable, (n, j) float64 → (n, j) float64, the product with the
        SPD preconditioner M ≈ Q⁻¹
    rhs : (n, k) float64 right-hand sides B
    initial : optional (n, k) float64 starting guess X₀ (default zeros)
    tolerance : float > 0, the relative residual ‖B_j − Q X_j‖ / ‖B_j‖ every
        column must reach
    max_iterations : int ≥ 1
    attainable : optional float ≥ tolerance. A tolerance near the rounding
        floor may be out of reach: once the worst column is below `attainable`
        and has stagnated (not halved in _STAGNATION_WINDOW iterations), the
        solve stops there as converged to the accuracy rounding allows. With
        it, a solve whose rate over that window projects past
        `max_iterations`, once a quarter of them are spent, fails then
        instead of at the cap, so that a caller can fall back early.

    Returns
    -------
    solution : (n, k) float64 X
    iterations : int, products with Q taken (0 when X₀ already meets the tolerance)

    Raises
    ------
    ValueError when some column has not reached the tolerance after
    `max_iterations`, or when a search direction has no positive curvature (Q or
    M not SPD).
    """
    rhs = np.asarray(rhs, dtype=np.float64)
    norms = np.linalg.norm(rhs, axis=0)
    scale = np.where(norms > 0, norms, 1.0)
    rhs = rhs / scale
    if initial is None:
        solution = np.zeros_like(rhs)
        residual = rhs.copy()
    else:
        solution = np.asarray(initial, dtype=np.float64) / scale
        residual = rhs - apply(solution)
    iterations = 0
    if _converged(residual, tolerance):
        return solution * scale, iterations
    search = precondition(residual)
    worst_history = []
    while iterations < max_iterations:
        product = apply(search)
        eigenvalues, eigenvectors = np.linalg.eigh(search.T @ product)
        largest = eigenvalues[-1]
        if not largest > 0:
            raise ValueError(
                "conjugate gradients stopped: a search direction has no positive curvature "
                "(the system or the preconditioner is not positive definite)"
            )
        kept = eigenvalues > _DROP * largest
        orthonormalize = eigenvectors[:, kept] / np.sqrt(eigenvalues[kept])
        search, product = search @ orthonormalize, product @ orthonormalize
        iterations += 1
        step = search.T @ residual
        solution += search @ step
        residual -= product @ step
        if _converged(residual, tolerance):
            return solution * scale, iterations
        if attainable is not None:
            worst_history.append(float(np.linalg.norm(residual, axis=0).max()))
            if _stagnated(worst_history, attainable):
                return solution * scale, iterations
            # CG speeds up as it goes, so a projection made early is pessimistic:
            # only one made past a quarter of the budget ends the solve.
            needed = _projected_iterations(worst_history, tolerance)
            if 4 * iterations >= max_iterations and iterations + needed > max_iterations:
                raise ValueError(
                    f"conjugate gradients converge too slowly: relative residual "
                    f"{worst_history[-1]:.2e} after {iterations} iterations, at this rate "
                    f"{iterations + needed:.0f} to reach {tolerance:.0e}"
                )
        preconditioned = precondition(residual)
        search = preconditioned - search @ (product.T @ preconditioned)
    worst = float(np.linalg.norm(residual, axis=0).max())
    raise ValueError(
        f"conjugate gradients did not converge in {max_iterations} iterations: relative "
        f"residual {worst:.2e} > tolerance {tolerance:.0e}"
    )


def _converged(residual, tolerance):
    """Every column's residual (of a unit right-hand side) within the tolerance."""
    return bool((np.linalg.norm(residual, axis=0) <= tolerance).all())


def _stagnated(worst_history, attainable):
    """Below `attainable` and no better than half the best of a window ago."""
    if len(worst_history) <= _STAGNATION_WINDOW or worst_history[-1] > attainable:
        return False
    earlier = min(worst_history[:-_STAGNATION_WINDOW])
    return min(worst_history[-_STAGNATION_WINDOW:]) > 0.5 * earlier


def _projected_iterations(worst_history, tolerance):
    """Iterations still needed to reach `tolerance` at the rate of the last window."""
    if len(worst_history) <= 2 * _STAGNATION_WINDOW:
        return 0.0
    now, then = worst_history[-1], worst_history[-1 - _STAGNATION_WINDOW]
    if now <= tolerance:
        return 0.0
    if not 0.0 < now < then:
        return np.inf
    rate = np.log(now / then) / _STAGNATION_WINDOW
    return float(np.log(tolerance / now) / rate)
