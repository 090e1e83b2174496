"""When a live object is solved: now, or once at the latest handle pose (coalescing).

A live solve runs inside ``depsgraph_update_post``, so while it runs Blender
neither redraws nor handles the next transform step of a drag. As long as a
solve fits in a frame that is what we want: the mesh follows in the same
frame. When it does not, solving every update would make the drag lag behind
the mouse. So in interactive Blender, an object whose last live solve took
longer than ``FRAME_BUDGET_SECONDS`` (and, once slow, until one takes under
half of it) is only marked pending by the handler, and a one-shot
``bpy.app.timers`` callback (``solve_pending``) solves every
pending object once, from its Empties' matrices at that moment: however many
updates arrived since, one solve at the latest pose.

Deterministic paths never defer: frame changes (playback, ``blender -b -a``
renders need the frame's shape before it is drawn) and background mode, which
is also how the ``bpy`` module runs, where timers never fire.

A drag's interactive shape is refined to the converged one once its handles
stop (``refinement``); any later solve of the object supersedes that.

Pending objects are kept by ``session_uid`` (a rename in between keeps them,
as it keeps their bindings), never by reference: references die on undo and
file load, where the handlers call ``reset``. The timer is registered as
persistent and ``reset`` unregisters it itself: the ``bpy`` 4.2 module crashes
at exit after Blender has dropped a non-persistent Python timer on file load.
"""

from time import perf_counter

import bpy

from . import bound, lifecycle, refinement
from .errors import DeformError, unexpected
from .guard import handlers_paused

# Blender redraws the viewport at the display's rate, typically 60 Hz. A solve
# within one frame delays nothing the user can see, so it stays in the handler
# and the mesh follows in the same frame; a longer one would hold back the next
# redraw and transform step, so it is deferred to the timer, at the cost of the
# mesh trailing its Empty by one pass of Blender's main loop.
FRAME_BUDGET_SECONDS = 1.0 / 60.0
# A slow object counts as fast again only once a solve takes under this fraction
# of the budget: solve times close to the budget (a machine's load varies from
# one to the next) would otherwise switch a drag between the paths every update.
RECOVERY_FRACTION = 0.5

_pending = {}  # session_uid → name (when marked) of the objects the timer is to solve
_last_solve_seconds = {}  # session_uid → wall time of its last live solve, matrices to mesh written
_slow = set()  # session_uids of the objects judged slow after their last live solve


def interactive():
    """True in a Blender with a window, where timers run between redraws."""
    return not bpy.app.background


def is_live(obj):
    """True for a mesh object that is bound with Live on."""
    return obj.type == "MESH" and obj.laplace_deform.is_bound and obj.laplace_deform.live


def is_slow(obj):
    """True if `obj`'s last live solve in this session took longer than a frame.

    An object already slow stays so until a solve takes under ``RECOVERY_FRACTION``
    of a frame. Unmeasured objects count as fast: their first solve runs at once
    and measures them.
    """
    limit = FRAME_BUDGET_SECONDS * (RECOVERY_FRACTION if obj.session_uid in _slow else 1.0)
    return _last_solve_seconds.get(obj.session_uid, 0.0) > limit


def report_failure(obj, error):
    """Show why `obj` did not solve in its panel status, and print it."""
    message = str(error)
    if obj.laplace_deform.status != message:
        lifecycle.set_status(obj, message)
        print(f"Laplace: {message}")


def waits_in_edit_mode(obj):
    """True, with a note in `obj`'s status (not printed), while `obj` is in Edit Mode.

    Nothing is wrong yet: Live waits, and the mesh catches up on leaving it.
    """
    if obj.mode != "EDIT":
        return False
    message = f"'{obj.name}' is in Edit Mode: Live waits, and catches up in Object Mode"
    lifecycle.set_status(obj, message, note=True)
    return True


def update(obj, depsgraph, warm_start=None, may_defer=False, fast_shape=False):
    """Bring `obj` up to date with its handles; failures go to its status.

    `warm_start`, and `fast_shape` as `interactive`, as for ``lifecycle.solve_live``.

    With `may_defer` (the depsgraph handler's updates), a slow object whose
    handles moved is left to the timer when Blender is interactive; otherwise
    it is solved now (``lifecycle.solve_live``, a no-op if nothing moved).
    """
    if waits_in_edit_mode(obj):
        return
    try:
        if may_defer and interactive() and is_slow(obj):
            if lifecycle.needs_solve(obj, depsgraph):
                defer(obj)
            else:  # solvable, and its shape is current: an old failure no longer holds
                lifecycle.set_status(obj, "")
        else:
            _solve_timed(obj, depsgraph, warm_start, fast_shape)
    except DeformError as error:
        report_failure(obj, error)
    except Exception as error:  # a defect: the other objects stay live all the same
        report_failure(obj, unexpected(obj, error))


def defer(obj):
    """Mark `obj` for the timer, and register the timer unless it already waits."""
    _pending[obj.session_uid] = obj.name
    if not bpy.app.timers.is_registered(solve_pending):
        bpy.app.timers.register(solve_pending, first_interval=0.0, persistent=True)


def solve_pending():
    """The timer: solve each pending object once, at its Empties' current matrices.

    Objects deleted or no longer live since they were marked are skipped;
    renamed ones are solved. Returns None, so the timer runs once: nothing can mark an object
    while it runs (the handlers are paused, and the Empties move only between
    main-loop passes), and the handler registers it again at the next update
    that needs it.
    """
    marked = sorted(_pending.items(), key=lambda item: item[1])
    _pending.clear()
    with handlers_paused():
        for uid, name in marked:
            obj = bound.find(uid, name)
            if obj is None or not is_live(obj) or waits_in_edit_mode(obj):
                continue
            try:
                # No depsgraph: the original objects hold the matrices the last
                # evaluation flushed back, the latest pose of each Empty.
                _solve_timed(obj, None, None, fast_shape=True)  # a deferred drag
            except DeformError as error:
                report_failure(obj, error)
            except Exception as error:  # a defect: the other objects are solved all the same
                report_failure(obj, unexpected(obj, error))
    return None


def pending_names():
    """Names of the objects waiting for the timer."""
    found = (bound.find(uid, name) for uid, name in _pending.items())
    return {obj.name for obj in found if obj is not None}


def _solve_timed(obj, depsgraph, warm_start, fast_shape=False):
    """``lifecycle.solve_live``, measuring the wall time of a solve that happened."""
    start = perf_counter()
    if lifecycle.solve_live(obj, depsgraph, warm_start=warm_start, interactive=fast_shape):
        _last_solve_seconds[obj.session_uid] = perf_counter() - start
        if is_slow(obj):
            _slow.add(obj.session_uid)
        else:
            _slow.discard(obj.session_uid)
        # A new shape supersedes any refinement; a drag's is refined once it stops.
        if fast_shape and interactive():
            refinement.start(obj)
        else:
            refinement.cancel(obj)
    _pending.pop(obj.session_uid, None)  # solved now, or nothing to solve: the timer need not


def reset():
    """Unregister the timer if it waits; forget pending objects and measured solve times.

    On file load, undo and redo (the objects are rebuilt) and
    on add-on unregister.
    """
    if bpy.app.timers.is_registered(solve_pending):
        bpy.app.timers.unregister(solve_pending)
    _pending.clear()
    _last_solve_seconds.clear()
    _slow.clear()
    refinement.reset()
