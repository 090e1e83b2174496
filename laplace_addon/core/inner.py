"""Inner products of equally shaped float64 arrays, ⟨a, b⟩ = Σ a·b over every entry.

By numpy's own loops (einsum), not BLAS: a threaded BLAS dot of a few 10⁵
entries waits for its threads, which on a shared or busy machine took 2–3 ms
where the product itself takes 15 µs (measured on the 10k tube; the iterative
solvers take several per iteration).
"""

import numpy as np


def inner(a, b):
    """⟨a, b⟩ for arrays `a`, `b` of one shape: a numpy float64, so that arithmetic
    on it follows ``np.errstate`` (the deformer stops an overflow by it)."""
    return np.einsum("i,i->", a.ravel(), b.ravel())
