"""Sparse Cholesky backends behind one interface: factor once, solve many.

    factorize(tril(A), backend) → Factorization,  Factorization.solve(B) = A⁻¹ B

A is a symmetric positive definite (n, n) sparse matrix, given by its lower
triangle only (half the memory while the factor is being built), and B an
(n, k) block of right-hand sides, solved together (k = 3 for x, y, z).

- ``cholmod``: CHOLMOD's Cholesky through ``cholespy`` [Nicolet et al.
  2021], given only the lower triangle. cholespy builds CHOLMOD's simplicial
  (left-looking, scalar) factorization with nested-dissection ordering; its
  solves are fast, its factorizations are bounded by scalar arithmetic.
- ``superlu``: scipy's SuperLU, set up for SPD matrices (minimum-degree ordering
  on Aᵀ + A, no pivoting, symmetric mode), several times faster than its
  general-matrix defaults on Laplacian systems.
- ``auto``: CHOLMOD when ``cholespy`` imports, SuperLU otherwise.

``cholespy`` is imported on first use, not at module load, so that a missing or
broken install only narrows the choice of backend.
"""

import contextlib
import os
import sys
import tempfile

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

BACKENDS = ("auto", "cholmod", "superlu")


def cholmod_available():
    """True when ``cholespy`` (CHOLMOD) can be imported."""
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_backend(backend):
    """The concrete backend name that `backend` ("auto", "cholmod" or "superlu") means here."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    if backend == "auto":
        return "cholmod" if cholmod_available() else "superlu"
    if backend == "cholmod" and not cholmod_available():
        raise ValueError("backend 'cholmod' needs the cholespy package, which is not installed")
    return backend


class CholmodFactorization:
    """CHOLMOD Cholesky factor of an SPD matrix (via ``cholespy``)."""

    name = "cholmod"

    def __init__(self, lower):
        from cholespy import CholeskySolverD, MatrixType

        lower = sp.csr_matrix(lower)
        lower.sort_indices()
        self.size = lower.shape[0]
        try:
            with _stdout_kept_from_cholmod():
                self._solver = CholeskySolverD(
                    self.size,
                    lower.indptr.astype(np.int32, copy=False),
                    lower.indices.astype(np.int32, copy=False),
                    np.ascontiguousarray(lower.data, dtype=np.float64),
                    MatrixType.CSR,
                )
        except ValueError as error:
            raise ValueError(f"the system matrix is not positive definite ({error})") from error

    def solve(self, rhs):
        rhs = np.ascontiguousarray(rhs, dtype=np.float64)
        solution = np.empty_like(rhs)
        self._solver.solve(rhs, solution)
        return solution


@contextlib.contextmanager
def _stdout_kept_from_cholmod():
    """Keep CHOLMOD's C-level warnings off stdout, which may be a command's output.

    CHOLMOD prints "CHOLMOD warning: not positive definite" with printf before
    cholespy raises: file descriptor 1 goes to a temporary file meanwhile. On
    success whatever else was written there (another thread's output) is
    passed on; on failure the error raised says it instead.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 1)
        failed = True
        try:
            yield
            failed = False
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            if not failed:
                captured.seek(0)
                text = captured.read()
                if text:
                    os.write(1, text)


class SuperLUFactorization:
    """SuperLU factor of an SPD matrix, with orderings and pivoting chosen for SPD."""

    name = "superlu"

    def __init__(self, lower):
        self.size = lower.shape[0]
        strict = sp.tril(lower, k=-1)
        try:
            self._lu = spla.splu(
                sp.csc_matrix(lower + strict.T),
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as error:
            raise ValueError(f"the system matrix is singular ({error})") from error

    def solve(self, rhs):
        return self._lu.solve(np.asarray(rhs, dtype=np.float64))


def factorize(lower, backend="auto"):
    """Factor the SPD matrix whose lower triangle is `lower`; see the module docstring.

    Parameters
    ----------
    lower : (n, n) scipy.sparse matrix, the lower triangle (diagonal included) of a
        symmetric positive definite matrix; entries above the diagonal are ignored
    backend : "auto" | "cholmod" | "superlu"

    Returns
    -------
    CholmodFactorization | SuperLUFactorization, with ``solve((n, k)) -> (n, k)``
    """
    name = resolve_backend(backend)
    lower = sp.tril(lower, format="csr")
    if name == "cholmod":
        return CholmodFactorization(lower)
    return SuperLUFactorization(lower)
