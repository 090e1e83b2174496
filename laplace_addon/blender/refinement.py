"""Refinement when the handles stop: a drag's interactive ARAP shape converged in slices.

A drag shows ``arap``'s interactive shape (``lifecycle.solve_live(...,
interactive=True)``). Once the handles have been still for ``SETTLE_SECONDS``,
a persistent ``bpy.app.timers`` callback (``refine_pending``) runs the
converged solve of its handles' pose (``core.refinement``: the engine's
converged solve, cold as a render's, resumable between pieces of bounded cost),
running pieces while the next is expected to end within ``SLICE_SECONDS`` and
then returning to Blender's main loop, so a call blocks it for a slice, overrun
only by a piece that takes longer than the ones like it before. Every
``PREVIEW_SECONDS`` or more the latest shape the solve reached is written (each
of lower energy than the last: the mesh settles in view), and when the solve has
converged its shape is; the panel says "Refining…" meanwhile and "Converged"
after (``label``). A preview costs its write and what Blender's main loop does
with the written mesh before it is back to its pace (the evaluation of the mesh
and what depends on it, the redraws: a viewport's anti-aliasing redraws a
changed scene several times): measured at each (``_PreviewCost``, kept per
object from one refinement to the next), it spaces the next so that previews
take at most ``PREVIEW_SHARE`` of the refinement's time, however heavy the
scene or slow its drawing.

Any solve of the object (a new move, a frame change, an operator) supersedes
a running refinement: the scheduler cancels it, and the timer drops one that
became stale by another path (a deform, a rebind, Reset, Unbind, Edit Mode, an
Empty moved), so an old refinement's result is never written. A frame change
solves cold over an interactive shape (``lifecycle.solve_live``) and keeps a
refined one, which is its cold solve already: a rendered frame never depends
on the frames before it. Headless Blender never refines: its
solves are converged already, and its timers do not run.

Refinements are kept by object (``session_uid``, as the bindings are: a rename
in the Outliner keeps them), with the binding they refine; ``reset`` drops them
all (file load, undo, unregister).
"""

import dataclasses
from time import perf_counter

import bpy
import numpy as np

from . import bound, lifecycle, session, stored
from .errors import DeformError, unexpected
from .guard import handlers_paused

# One frame at 30 fps: the longest the timer holds Blender's main loop, give or
# take the piece that crosses it.
SLICE_SECONDS = 1.0 / 30.0
# Handles still for this long count as stopped: transform steps of a drag come
# at the display's rate, so a shorter pause is a drag still under way.
SETTLE_SECONDS = 0.1
# How often a refinement's progress is shown: often enough to watch the shape
# settle, seldom enough that the redraws cost little of the solve (the write and
# the evaluation after it take ~1.5 ms at 10⁵ vertices in the bpy module).
PREVIEW_SECONDS = 0.25
# The most of a refinement's time its previews may take. Under a software
# renderer (Blender 4.3.2 under Xvfb) each redraw of a 20,000-vertex tube took
# ~0.22 s, and the viewport redrew several times after each change: with one
# preview every 0.25 s the timer ran every 0.26 s, 24 s to "Converged" for 2.3 s
# of solving.
PREVIEW_SHARE = 0.2
# The main loop's usual gap between two of the timer's calls (beyond the wait it
# asked for): the smallest since the timer began, and at most _IDLE_GAP, what
# an idle Blender takes (4.3.2: a timer asking for no wait ran every 5.1 ms).
# All the gaps before a preview can follow a drag's own redraws, and a preview's
# cost is counted against the usual gap: too large a one would hide it. The loop
# is back to its pace once a gap is within _SETTLED_SECONDS, or half, of the
# usual; a preview's cost is counted over at most _PREVIEW_CALLS calls.
_IDLE_GAP = 0.005
_SETTLED_SECONDS = 0.002
_PREVIEW_CALLS = 32
REFINING, CONVERGED = "Refining…", "Converged"


@dataclasses.dataclass
class _PreviewCost:
    """Seconds a refinement's last preview cost: its write, and the main loop's gaps
    between the timer's calls beyond their usual, until they are back to it."""

    seconds: float = 0.0  # the last measured
    counting: float = None  # the current preview's so far, while the loop has not settled
    usual: float = 0.0  # the loop's gap before it
    calls: int = 0

    def written(self, seconds, usual):
        self.counting, self.usual, self.calls = seconds, usual, 0

    def gap(self, seconds):
        """One gap between two calls of the timer (seconds beyond the wait it asked for)."""
        if self.counting is None:
            return
        self.counting += max(seconds - self.usual, 0.0)
        self.calls += 1
        settled = seconds <= self.usual + max(0.5 * self.usual, _SETTLED_SECONDS)
        if settled or self.calls >= _PREVIEW_CALLS:
            self.seconds, self.counting = self.counting, None

    @property
    def estimate(self):
        """The last preview's cost, or the current one's so far if already more."""
        return max(self.seconds, self.counting or 0.0)


@dataclasses.dataclass
class _Entry:
    uid: int  # the object's session_uid
    name: str  # its name when last seen, to find it by without a search
    binding: session.Binding
    refinement: object  # core.refinement.Refinement
    solved_matrices: list  # the handles' solved poses its interactive shape was for
    not_before: float  # clock time at which it may run
    shown_at: float  # clock time of its last preview (of its start before the first)
    preview_cost: _PreviewCost


_running = {}  # object session_uid → _Entry
_converged = set()  # session_uids of objects showing a refined shape
_preview_costs = {}  # object session_uid → _PreviewCost, kept from one refinement to the next
# The main loop's pace: when the timer's next call is due, and the smallest gap
# between two calls since the timer began.
_next_due = None
_quickest_gap = None


def start(obj):
    """Refine `obj`'s interactive shape, just written, once its handles have settled.

    A no-op unless the binding's last solve was an interactive ``arap`` one.
    """
    cancel(obj)
    binding = session.lookup_any(obj)
    if binding is None or binding.deformer.stats.result != "interactive":
        return
    now = perf_counter()
    # An object's previews cost what its scene's drawing does: the last refinement's
    # measure spaces this one's first preview too.
    preview_cost = _preview_costs.setdefault(obj.session_uid, _PreviewCost())
    preview_cost.counting = None
    _running[obj.session_uid] = _Entry(
        obj.session_uid,
        obj.name,
        binding,
        binding.deformer.refinement(),
        _solved_matrices(obj),
        now + SETTLE_SECONDS,
        now,
        preview_cost,
    )
    lifecycle.redraw_sidebars()
    if not bpy.app.timers.is_registered(refine_pending):
        bpy.app.timers.register(refine_pending, first_interval=SETTLE_SECONDS, persistent=True)


def cancel(obj):
    """Stop refining `obj` (its result is never written) and forget that it converged."""
    if _running.pop(obj.session_uid, None) is not None or obj.session_uid in _converged:
        _converged.discard(obj.session_uid)
        lifecycle.redraw_sidebars()


def label(obj):
    """What the panel says of `obj`'s refinement: ``REFINING``, ``CONVERGED`` or ""."""
    if obj.session_uid in _running:
        return REFINING
    return CONVERGED if obj.session_uid in _converged else ""


def refining_names():
    """Names of the objects being refined."""
    return {obj.name for obj in map(_object, _running.values()) if obj is not None}


def refine_pending():
    """The timer: one slice of refinement over the objects whose handles settled.

    Writes each refinement's latest shape once its preview interval has passed
    since the last (``_preview_interval``), then runs its pieces, in turn,
    within ``SLICE_SECONDS`` of the call (``Refinement.run``); writes each that
    converged. Returns the interval to the next call, or None (the timer ends)
    when none is left.
    """
    global _next_due, _quickest_gap
    clock = perf_counter  # the module's, read at each call, so that another can stand in
    begin = clock()
    if _next_due is not None:
        gap = max(begin - _next_due, 0.0)
        for entry in _running.values():
            entry.preview_cost.gap(gap)
        _quickest_gap = gap if _quickest_gap is None else min(_quickest_gap, gap)
    for uid, entry in sorted(_running.items(), key=lambda item: item[1].name):
        obj = _object(entry)
        if obj is None or not _still_current(obj, entry):
            del _running[uid]
            continue
        if entry.not_before > begin or clock() - begin >= SLICE_SECONDS:
            continue
        if begin - entry.shown_at >= _preview_interval(entry):
            shape = entry.refinement.take_preview()
            if shape is not None:
                writing = clock()
                _write(obj, entry, shape)
                entry.shown_at = clock()
                usual = _IDLE_GAP if _quickest_gap is None else min(_quickest_gap, _IDLE_GAP)
                entry.preview_cost.written(entry.shown_at - writing, usual)
        left = SLICE_SECONDS - (clock() - begin)
        if left <= 0:
            continue
        try:
            finished = entry.refinement.run(left, clock)
        except ValueError:  # stale after all, or overflowed: the interactive shape stays
            del _running[uid]
            continue
        except Exception as error:  # a defect: this refinement ends, the others go on
            del _running[uid]
            lifecycle.set_status(obj, str(unexpected(obj, error)))
            continue
        if finished:
            del _running[uid]
            if _write(obj, entry, entry.refinement.positions):
                # Solved cold: the shape a frame change or a render would solve again.
                entry.binding.shown_warm = False
                _converged.add(uid)
                lifecycle.redraw_sidebars()
    if not _running:
        _next_due = None
        _quickest_gap = None
        lifecycle.redraw_sidebars()
        return None
    returned = clock()
    wait = max(min(entry.not_before - returned for entry in _running.values()), 0.0)
    _next_due = returned + wait
    return wait


def _object(entry):
    """The object `entry` refines (renamed or not), or None once deleted."""
    obj = bound.find(entry.uid, entry.name)
    if obj is not None:
        entry.name = obj.name
    return obj


def _preview_interval(entry):
    """Seconds from `entry`'s last preview to its next: PREVIEW_SECONDS, or more for a
    costly one, so that previews take at most PREVIEW_SHARE of the time."""
    return max(PREVIEW_SECONDS, entry.preview_cost.estimate / PREVIEW_SHARE)


def _still_current(obj, entry):
    """Whether `entry` still refines what `obj` shows, for handles that have not moved."""
    try:
        return (
            obj.type == "MESH"
            and obj.mode != "EDIT"
            and obj.laplace_deform.is_bound
            and obj.laplace_deform.live
            and session.lookup_any(obj) is entry.binding
            and not entry.refinement.stale
            and all(
                np.array_equal(now, then)
                for now, then in zip(_solved_matrices(obj), entry.solved_matrices, strict=True)
            )
            and not lifecycle.needs_solve(obj)
        )
    except (DeformError, ValueError):  # unsolvable now, or the handles changed
        return False


def _write(obj, entry, positions):
    """Write a refinement's (n, 3) `positions` (its result or a preview): True if written."""
    try:
        with handlers_paused():
            lifecycle.write_solved(obj, entry.binding, entry.binding.symmetrized(positions))
    except DeformError:  # refused (non-finite): the shape shown before stays
        return False
    return True


def _solved_matrices(obj):
    return [np.array(stored.pose(handle.solved_matrix)) for handle in obj.laplace_deform.handles]


def reset():
    """Unregister the timer if it waits; drop every refinement (load, undo, unregister)."""
    global _next_due, _quickest_gap
    if bpy.app.timers.is_registered(refine_pending):
        bpy.app.timers.unregister(refine_pending)
    _running.clear()
    _converged.clear()
    _preview_costs.clear()
    _next_due = None
    _quickest_gap = None
