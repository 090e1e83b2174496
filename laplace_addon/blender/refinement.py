"""Refinement when the handles stop: a drag's interactive ARAP shape converged in slices.

A drag shows ``arap``'s interactive shape (``lifecycle.solve_live(...,
interactive=True)``). Once the handles have been still for ``SETTLE_SECONDS``,
a persistent ``bpy.app.timers`` callback (``refine_pending``) continues the
converged solve from that shape (``core.refinement``: the engine's
converged solve, resumable between pieces of bounded cost), running pieces
while the next is expected to end within ``SLICE_SECONDS`` and then returning
to Blender's main loop, so a call blocks it for a slice, overrun only by a
piece that takes longer than the ones like it before. Every
``PREVIEW_SECONDS`` the latest shape the solve reached is written (each of
lower energy than the last: the mesh settles in view), and when the solve has
converged its shape is; the panel says "Refining…" meanwhile and "Converged"
after (``label``).

Any solve of the object (a new move, a frame change, an operator) supersedes
a running refinement: the scheduler cancels it, and the timer drops one that
became stale by another path (a deform, a rebind, Reset, Unbind, Edit Mode, an
Empty moved), so an old refinement's result is never written. A frame change
solves cold whatever was refined (``lifecycle.solve_live``): a rendered frame
never depends on the frames before it. Headless Blender never refines: its
solves are converged already, and its timers do not run.

Refinements are kept by object name, with the binding they refine; ``reset``
drops them all (file load, undo, unregister).
"""

import dataclasses
from time import perf_counter

import bpy
import numpy as np

from . import lifecycle, session, stored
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
REFINING, CONVERGED = "Refining…", "Converged"


@dataclasses.dataclass
class _Entry:
    binding: session.Binding
    refinement: object  # core.refinement.Refinement
    solved_matrices: list  # the handles' solved poses its interactive shape was for
    not_before: float  # clock time at which it may run
    shown_at: float  # clock time of its last preview (of its start before the first)


_running = {}  # object name → _Entry
_converged = set()  # names of objects showing a refined shape


def start(obj):
    """Refine `obj`'s interactive shape, just written, once its handles have settled.

    A no-op unless the binding's last solve was an interactive ``arap`` one.
    """
    cancel(obj)
    binding = session.lookup_any(obj)
    if binding is None or binding.deformer.stats.result != "interactive":
        return
    now = perf_counter()
    _running[obj.name] = _Entry(
        binding,
        binding.deformer.refinement(),
        _solved_matrices(obj),
        now + SETTLE_SECONDS,
        now,
    )
    lifecycle.redraw_sidebars()
    if not bpy.app.timers.is_registered(refine_pending):
        bpy.app.timers.register(refine_pending, first_interval=SETTLE_SECONDS, persistent=True)


def cancel(obj):
    """Stop refining `obj` (its result is never written) and forget that it converged."""
    if _running.pop(obj.name, None) is not None or obj.name in _converged:
        _converged.discard(obj.name)
        lifecycle.redraw_sidebars()


def label(obj):
    """What the panel says of `obj`'s refinement: ``REFINING``, ``CONVERGED`` or ""."""
    if obj.name in _running:
        return REFINING
    return CONVERGED if obj.name in _converged else ""


def refining_names():
    """Names of the objects being refined."""
    return set(_running)


def refine_pending():
    """The timer: one slice of refinement over the objects whose handles settled.

    Writes each refinement's latest shape if its last was shown ``PREVIEW_SECONDS``
    ago, then runs its pieces, in turn, within ``SLICE_SECONDS`` of the call
    (``Refinement.run``); writes each that converged. Returns the interval to
    the next call, or None (the timer ends) when none is left.
    """
    clock = perf_counter  # the module's, read at each call, so that another can stand in
    begin = clock()
    for name in sorted(_running):
        entry = _running[name]
        obj = bpy.data.objects.get(name)
        if obj is None or not _still_current(obj, entry):
            del _running[name]
            continue
        if entry.not_before > begin or clock() - begin >= SLICE_SECONDS:
            continue
        if begin - entry.shown_at >= PREVIEW_SECONDS:
            shape = entry.refinement.take_preview()
            if shape is not None:
                _write(obj, entry, shape)
                entry.shown_at = clock()
        left = SLICE_SECONDS - (clock() - begin)
        if left <= 0:
            continue
        try:
            finished = entry.refinement.run(left, clock)
        except ValueError:  # stale after all, or overflowed: the interactive shape stays
            del _running[name]
            continue
        except Exception as error:  # a defect: this refinement ends, the others go on
            del _running[name]
            lifecycle.set_status(obj, str(unexpected(obj, error)))
            continue
        if finished:
            del _running[name]
            if _write(obj, entry, entry.refinement.positions):
                _converged.add(obj.name)
                lifecycle.redraw_sidebars()
    if not _running:
        lifecycle.redraw_sidebars()
        return None
    waits = [entry.not_before - clock() for entry in _running.values()]
    return max(min(waits), 0.0)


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
    if bpy.app.timers.is_registered(refine_pending):
        bpy.app.timers.unregister(refine_pending)
    _running.clear()
    _converged.clear()
