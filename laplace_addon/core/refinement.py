"""A converged solve run in slices: refining a drag's interactive shape once the handles stop.

``LaplacianDeformer.refinement()`` runs ``arap``'s converged solve
(arap_newton.py: trust-region Newton–CG on E(V′) = min_R E(V′, R)) for the
last interactive result's targets, cold as a render's, so that the refined
shape is the render's. The solve is a generator of pieces (pieces.py), each of
bounded cost: a sparse product over the cells (covariances, loads), a
gradient's residual, a block of cells of a linearization, a Hessian product or
a local step, a back-substitution with the bind's factor, a few curvature
pairs of the preconditioner (arap_newton.py: ``converging``); at n vertices
none is more than O(n), and at 10⁵ vertices none takes more than a fraction of
a frame. A caller with a frame to spare runs pieces while the next one is
expected to fit its budget (``run``), and the next slice resumes at the next
frame. The pieces come in a near-fixed order (a CG iteration's are the same
every time), so the next is expected to take as long as the longest of the
last ``RECENT_PIECES`` that followed a piece of the same name as the last one:
a slice exceeds the budget only by what a piece exceeds that, and at most by
one piece.

A refinement is single-threaded and holds its own Newton state, so a deform
between two slices leaves it intact but makes it stale: its result would
overwrite a newer one, and ``step`` refuses it. A stale or abandoned
refinement is simply dropped.

On the way, ``take_preview`` gives the latest iterate the solve kept: each of
lower ARAP energy than the one before, its constraints held as the result's are
(hard ones exactly), for a caller that shows the shape settling (the Blender
timer writes one every ``PREVIEW_SECONDS`` of its own).

Inputs: the solver's generator of pieces returning the (u, 3) displacement,
and the deformer's callbacks (positions from it; whether no deform came since;
the error for a floating-point overflow; the positions of the latest iterate
not yet previewed, or None). Output: ``positions`` (n, 3) float64.
"""

import collections
import time

import numpy as np

# How many of the pieces that followed one of a name the next piece after it is
# expected to be as long as the longest of: a few, so that one stretched by
# another process is soon forgotten.
RECENT_PIECES = 8
# The next piece is budgeted at this multiple of that expectation: a piece of
# the same kind varies with the machine's load (at 100k vertices a slice
# overran 1/30 s in 127 of 1934 slices budgeted at 1×, in 15 of 2576 at 1.5×).
EXPECTED_MARGIN = 1.5


class Refinement:
    """A resumable converged solve (``LaplacianDeformer.refinement``).

    Attributes
    ----------
    positions : (n, 3) float64, the converged shape, or None until it finished
    pieces : int, pieces run so far; seconds : float, their total wall time
    last_piece : str, what the last piece did
    """

    def __init__(self, pieces, finish, current, overflow, preview=None):
        self._pieces = pieces
        self._finish = finish
        self._current = current
        self._overflow = overflow
        self._preview = preview
        self.positions = None
        self.pieces = 0
        self.seconds = 0.0
        self.last_piece = ""  # the name of the piece run last ("hessian product: loads", …)
        # Name → seconds of the last RECENT_PIECES pieces that followed one of that name.
        self._following = collections.defaultdict(lambda: collections.deque(maxlen=RECENT_PIECES))
        self._longest = 0.0  # seconds of the longest piece so far

    @property
    def done(self):
        """True once the converged shape is in ``positions``."""
        return self.positions is not None

    @property
    def stale(self):
        """True when the deformer has deformed since this refinement began."""
        return not self.done and not self._current()

    def take_preview(self):
        """(n, 3) float64 positions of the latest iterate kept since the last call, or None.

        None too once finished (``positions`` holds the result) or stale (the
        iterate is for targets a deform has replaced).
        """
        if self.done or self.stale or self._preview is None:
            return None
        return self._preview()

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
        """Run pieces while the next is expected to end within `budget_seconds` of `clock`.

        True once finished. The next piece is expected to last (on `clock`)
        ``EXPECTED_MARGIN`` times as long as the longest of the last
        ``RECENT_PIECES`` that followed a piece of the last one's name, or as
        the longest so far after a name not seen before; a slice lasts at most
        the budget plus what a piece exceeds that, and never more than the
        budget plus one piece. At least one piece runs, so a slice always
        progresses.
        """
        start = clock()
        while True:
            previous = self.last_piece
            before = clock()
            finished = self.step()
            after = clock()
            self._following[previous].append(after - before)
            self._longest = max(self._longest, after - before)
            if finished:
                return True
            following = self._following.get(self.last_piece)
            expected = EXPECTED_MARGIN * (max(following) if following else self._longest)
            if after - start + expected > budget_seconds:
                return False
