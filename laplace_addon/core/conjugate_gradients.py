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


def block_pcg(apply, precondition, rhs, initial=None, tolerance=1e-12, max_iterations=1000):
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
