"""A converged solve run in slices: refining a drag's interactive shape once the handles stop.

``LaplacianDeformer.refinement()`` continues ``arap``'s converged solve
(arap_newton.py: trust-region Newton–CG on E(V′) = min_R E(V′, R)) from the
last interactive result. The solve is a generator of pieces, each of bounded
cost: one gradient, one linearization, one CG iteration's Hessian product or
preconditioner solve (one back-substitution with the bind's factor), or one
trial step's local step; at n vertices each is O(n). A caller with a frame to
spare runs pieces until its budget is spent (``run``), so a slice exceeds the
budget by at most one piece, and resumes at the next frame.

A refinement is single-threaded and holds its own Newton state, so a deform
between two slices leaves it intact but makes it stale: its result would
overwrite a newer one, and ``step`` refuses it. A stale or abandoned
refinement is simply dropped.

Inputs: the solver's generator of pieces returning the (u, 3) displacement,
and the deformer's callbacks (positions from it; whether no deform came since;
the error for a floating-point overflow). Output: ``positions`` (n, 3) float64.
"""

import time

import numpy as np


class Refinement:
    """A resumable converged solve (``LaplacianDeformer.refinement``).

    Attributes
    ----------
    positions : (n, 3) float64, the converged shape, or None until it finished
    pieces : int, pieces run so far; seconds : float, their total wall time
    last_piece : str, what the last piece did
    """

    def __init__(self, pieces, finish, current, overflow):
        self._pieces = pieces
        self._finish = finish
        self._current = current
        self._overflow = overflow
        self.positions = None
        self.pieces = 0
        self.seconds = 0.0
        self.last_piece = ""  # the name of the piece run last ("hessian product", …)

    @property
    def done(self):
        """True once the converged shape is in ``positions``."""
        return self.positions is not None

    @property
    def stale(self):
        """True when the deformer has deformed since this refinement began."""
        return not self.done and not self._current()

    def step(self):
        """Run one piece. True once finished.

        Raises ValueError when stale (a deform came since) or when the solve
        overflows floating point; the refinement is then dead.
        """
        if self.done:
            return True
        if self.stale:
            raise ValueError("stale refinement: the deformer has deformed since it began")
        start = time.perf_counter()
        try:
            with np.errstate(over="raise", invalid="raise"):
                self.last_piece = next(self._pieces)
        except StopIteration as stop:
            self.seconds += time.perf_counter() - start
            self.positions = self._finish(stop.value, self.seconds)
        except FloatingPointError as error:
            raise self._overflow(error) from error
        else:
            self.seconds += time.perf_counter() - start
        self.pieces += 1
        return self.done

    def run(self, budget_seconds, clock=time.perf_counter):
        """Run pieces until finished or `budget_seconds` of `clock` have passed. True once finished.

        The budget is checked after each piece, so a slice lasts at most the
        budget plus one piece. At least one piece runs, so a slice always
        progresses.
        """
        start = clock()
        while not self.step():
            if clock() - start >= budget_seconds:
                return False
        return True
