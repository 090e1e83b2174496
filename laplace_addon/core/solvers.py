"""Sparse Cholesky backends behind one interface: factor once, solve many.

    factorize(tril(A), backend, solves) → Factorization,  Factorization.solve(B) = A⁻¹ B

A is a symmetric positive definite (n, n) sparse matrix, given by its lower
triangle only (half the memory while the factor is being built), and B an
(n, k) block of right-hand sides, solved together (k = 3 for x, y, z).

- ``supernodal``: CHOLMOD's supernodal Cholesky (BLAS-3 on dense supernodes)
  through ``cvxopt.cholmod``, AMD ordering. Its factorizations are 3–10× faster
  than ``cholmod``'s; its solves are not: cvxopt's ``solve`` calls CHOLMOD once
  per column, each a full pass over L, so k right-hand sides cost k passes where
  cholespy's cost ~1.3 (k = 3) to ~4 (k = 12).
- ``cholmod``: CHOLMOD's Cholesky through ``cholespy`` [Nicolet et al.
  2021], given only the lower triangle. cholespy builds CHOLMOD's simplicial
  (left-looking, scalar) factorization with nested-dissection ordering; its
  solves are fast, its factorizations are bounded by scalar arithmetic.
- ``superlu``: scipy's SuperLU, set up for SPD matrices (minimum-degree ordering
  on Aᵀ + A, no pivoting, symmetric mode), several times faster than its
  general-matrix defaults on Laplacian systems.
- ``auto``: chosen per system by what dominates its use, ``solves``: "few"
  (factored for a bind's responses, and after it solved by ``deform(targets)``
  only) takes ``supernodal`` below SUPERNODAL_BELOW unknowns, then ``cholmod``,
  then SuperLU; "many" (ARAP's global step, LSE's CG preconditioner and scale
  correction, any system without kept responses, and "few" from
  SUPERNODAL_BELOW on) takes ``cholmod``, then ``supernodal``, then SuperLU.
  No system is factored twice.

Measured (one process, 2 shared cores; cvxopt 1.3.3, cholespy 2.2.0), factor
and solves of 1, 3 and 12 right-hand sides in ms:

    system (unknowns)          cholmod factor · 1 · 3 · 12     supernodal factor · 1 · 3 · 12
    L̄ᵀL̄, tube-50k (49.7k)      1449 · 17 · 22 ·  77             210 · 15 ·  44 · 218
    L̄ᵀL̄, tube-100k (99.6k)     4020 · 37 · 49 · 187             683 · 45 · 146 · 506
    L̄ᵀL̄, igea (124k)           5161 · 54 · 64 · 200            1059 · 47 · 179 · 898
    L, igea (124k)              1202 · 26 · 36 · 130             334 · 22 ·  67 · 384

Hence "few" only: a ``deform(targets)`` on a supernodal factor is 1.7–2.2×
cholespy's (bench, tube-50k and tube-100k), ARAP's iterations would be ~2×.
And only below SUPERNODAL_BELOW: the factor is larger than cholespy's from
there (resident size after the factorization, igea's L̄ᵀL̄: 337 against 268
MiB; the input copies cost nothing at the peak, which is the factor itself).

Measured and not kept (one process per variant): a solve of the k columns as
one block through cvxopt's ``spsolve`` (CHOLMOD's blocked sparse solve; 13 s
for 3 columns at 100k, the sparse result's assembly); ``getfactor``'s sparse
L for our own block solves (3.5 s at 100k: more than the factorization saves);
orderings of our own passed as ``p=`` with ``nmethods=1``: AMD on the 1-ring
graph (igea: 2.1 GB) and reverse Cuthill–McKee (1.1 GB) against AMD's 0.25 GB,
and with the default ``nmethods`` CHOLMOD keeps AMD's; a geometric nested
dissection (16.3M against 18.0M entries in L at 100k, none fewer on igea;
ordering 0.4–0.9 s); its simplicial mode (no faster than cholespy's). cvxopt's
CHOLMOD has no METIS and exposes no supernode-relaxation settings. Giving the
upper triangle (the lower CSR read as CSC) saves CHOLMOD a transposed copy.

Threads: cvxopt's OpenBLAS on Linux is built single-threaded
(threadpoolctl: threading layer "disabled", 1 thread) and numpy's and
scipy's own pools are untouched, so nothing is oversubscribed and nothing is
set here.

``cholespy`` and ``cvxopt`` are imported on first use, not at module load, so
that a missing or broken install only narrows the choice of backend.
"""

import contextlib
import os
import sys
import tempfile

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

BACKENDS = ("auto", "supernodal", "cholmod", "superlu")
SOLVES = ("few", "many")
_AUTO_ORDER = {
    "few": ("supernodal", "cholmod", "superlu"),
    "many": ("cholmod", "supernodal", "superlu"),
}
_PACKAGES = {"supernodal": "cvxopt", "cholmod": "cholespy"}
# "auto" factors a "few"-solves system supernodal only below this many
# unknowns: cvxopt's CHOLMOD orders by AMD (it has no METIS), whose fill grows
# faster than cholespy's nested dissection, and the supernodal factor keeps its
# relaxed supernodes' zeros. Measured, the naive bind's peak memory against
# cholespy's: 0.97× at 49.7k unknowns (tube-50k), 1.08× at 74.6k, 1.10× at 99.6k,
# 1.20× on igea (124k); the crossing, interpolated, is near 56k.
SUPERNODAL_BELOW = 55_000


def cholmod_available():
    """True when ``cholespy`` (CHOLMOD, simplicial) can be imported."""
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return False
    return True


def supernodal_available():
    """True when ``cvxopt.cholmod`` (CHOLMOD, supernodal) can be imported."""
    try:
        import cvxopt.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


def _available(name):
    if name == "cholmod":
        return cholmod_available()
    if name == "supernodal":
        return supernodal_available()
    return True


def resolve_backend(backend, solves="many", size=0):
    """The concrete backend that `backend` means here for a system used as `solves` says.

    Parameters
    ----------
    backend : one of BACKENDS
    solves : "few" | "many", what dominates the system's use (see the module docstring)
    size : int ≥ 0, the system's unknowns: "few" from SUPERNODAL_BELOW on is "many"

    Raises
    ------
    ValueError for an unknown name, or a named backend whose package is not installed.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    if solves not in SOLVES:
        raise ValueError(f"unknown solves {solves!r}: expected one of {', '.join(SOLVES)}")
    if backend == "auto":
        few = solves == "few" and size < SUPERNODAL_BELOW
        return next(name for name in _AUTO_ORDER["few" if few else "many"] if _available(name))
    if not _available(backend):
        raise ValueError(
            f"backend {backend!r} needs the {_PACKAGES[backend]} package, which is not installed"
        )
    return backend


class SupernodalFactorization:
    """CHOLMOD's supernodal Cholesky factor of an SPD matrix (via ``cvxopt.cholmod``)."""

    name = "supernodal"

    def __init__(self, lower):
        from cvxopt import cholmod, spmatrix

        lower = sp.csr_matrix(lower)
        self.size = size = lower.shape[0]
        # The lower triangle's CSR arrays read as CSC are the upper triangle: given
        # as uplo="U", CHOLMOD's supernodal numeric step takes it without the
        # transposed copy a lower triangle costs (26 MiB less peak on igea).
        columns = np.repeat(np.arange(size, dtype=np.int64), np.diff(lower.indptr))
        matrix = spmatrix(
            np.ascontiguousarray(lower.data, dtype=np.float64),
            lower.indices.astype(np.int64),
            columns,
            (size, size),
        )
        del columns
        self._cholmod = cholmod
        with _cvxopt_options(cholmod):
            self._factor = cholmod.symbolic(matrix, uplo="U")
            try:
                cholmod.numeric(matrix, self._factor)
            except ArithmeticError as error:
                raise ValueError(
                    "the system matrix is not positive definite (CHOLMOD stopped at column "
                    f"{error.args[0]})"
                ) from error

    def solve(self, rhs):
        """A⁻¹ B for B of shape (n,) or (n, k), in a column-major buffer cvxopt solves in place."""
        from cvxopt import matrix

        rhs = np.asarray(rhs, dtype=np.float64)
        columns = 1 if rhs.ndim == 1 else rhs.shape[1]
        buffer = matrix(0.0, (self.size, columns))
        # A (n, k) Fortran-ordered view of cvxopt's own memory: no conversion either way.
        solution = np.asarray(buffer)
        solution[...] = rhs.reshape(self.size, columns)
        with _cvxopt_options(self._cholmod):
            self._cholmod.solve(self._factor, buffer)
        return solution.reshape(rhs.shape)


@contextlib.contextmanager
def _cvxopt_options(cholmod):
    """cvxopt's CHOLMOD settings for this module's calls, whatever another add-on set.

    cvxopt reads the module attribute ``cholmod.options`` (a dict) at every call;
    it is replaced for the call and put back after: supernodal LLᵀ, AMD
    ordering, nothing printed.
    """
    saved = cholmod.options
    cholmod.options = {"supernodal": 2, "print": 0}
    try:
        yield
    finally:
        cholmod.options = saved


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


def factorize(lower, backend="auto", solves="many"):
    """Factor the SPD matrix whose lower triangle is `lower`; see the module docstring.

    Parameters
    ----------
    lower : (n, n) scipy.sparse matrix, the lower triangle (diagonal included) of a
        symmetric positive definite matrix; entries above the diagonal are ignored
    backend : one of BACKENDS
    solves : "few" | "many", what dominates this system's use: how "auto" chooses

    Returns
    -------
    SupernodalFactorization | CholmodFactorization | SuperLUFactorization, with
    ``name`` and ``solve((n, k)) -> (n, k)``
    """
    name = resolve_backend(backend, solves, lower.shape[0])
    lower = sp.tril(lower, format="csr")
    if name == "supernodal":
        return SupernodalFactorization(lower)
    if name == "cholmod":
        return CholmodFactorization(lower)
    return SuperLUFactorization(lower)
