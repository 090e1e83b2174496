"""Application handlers: the live solve, and dropping session caches when data reloads.

- ``depsgraph_update_post`` and ``frame_change_post``: re-solve each bound,
  live mesh object whose handle Empties moved (``binding.solve_live``
  compares matrices with a tolerance, so the updates our own writes cause,
  saves and no-op updates cost no solve). Frame changes always solve at once:
  renders with ``blender -b -a`` need the mesh deformed before the frame is
  drawn. Depsgraph updates do too, except in interactive Blender for an object
  whose solves take longer than a frame: ``scheduler`` then coalesces them
  into one timer solve at the latest pose, so a drag does not lag behind.
- ``load_post``, ``undo_post``, ``redo_post``: Python references, pending
  solves and the factorizations may no longer match the data; drop them all.
  The next update that needs one rebinds from what the file stores.
- Turning Live on tags nothing for the depsgraph, so no handler would run until
  something else changed: a message-bus subscription to ``live`` catches the
  object up at once with Empties moved while it was off. (A property update
  callback would do it more directly, but the bpy 4.2 module crashes at exit
  when a property holds a Python callback.) Interactive Blender delivers
  message-bus notifications; a script that turns Live on in the background
  calls ``on_live_switched`` or lets the next update solve.
- A mode switch (Edit Mode and back) is subscribed to the same way, through
  ``Object.mode``: the status an Edit Mode left ("… is in Edit Mode …") is
  cleared, or set, as soon as the mode changes, not at the next handle move.

All are ``@persistent`` so that loading a file keeps them; the subscription,
which loading a file clears, is made again by ``load_post``.
"""

import bpy
from bpy.app.handlers import persistent

from . import bound, scheduler, session
from .guard import handlers_paused, paused
from .properties import LaplaceDeformSettings

# The message bus identifies a subscription by its owner: any object, kept for
# the session. A reload of this module keeps its globals, so the owner survives
# it and ``register`` still clears the subscription made before the reload
# (one left behind crashes the bpy 4.2 module at exit).
_SUBSCRIPTION_OWNER = globals().get("_SUBSCRIPTION_OWNER") or object()


def live_objects(scene):
    """Mesh objects of `scene` that are bound with Live on (``bound``: only those are visited)."""
    return [
        obj
        for obj in bound.objects()
        if scheduler.is_live(obj) and scene.objects.get(obj.name) is not None
    ]


def update_live_objects(scene, depsgraph, warm_start=None, may_defer=False, interactive=False):
    """Update every live object whose handles moved; failures go to its panel status.

    `may_defer` lets slow solves wait for the scheduler's timer (see ``scheduler.update``);
    `warm_start` and `interactive` as for ``lifecycle.solve_live``.
    """
    for obj in live_objects(scene):
        scheduler.update(
            obj, depsgraph, warm_start=warm_start, may_defer=may_defer, fast_shape=interactive
        )


def note_geometry_updates(depsgraph):
    """Tell the session which meshes' geometry changed: their topology is checked again."""
    uids = set()
    for update in depsgraph.updates:
        if not update.is_updated_geometry:
            continue
        # The evaluated copies the updates name have no session_uid of their own.
        data = update.id.original
        if isinstance(data, bpy.types.Object):
            data = data.data
        if isinstance(data, bpy.types.Mesh):
            uids.add(data.session_uid)
    session.geometry_updated(uids)


@persistent
def on_depsgraph_update(scene, depsgraph):
    # Before the pause check: a geometry change made while paused counts too.
    note_geometry_updates(depsgraph)
    if paused():
        return
    with handlers_paused():
        # A drag in a window takes the interactive shape (refined once it stops);
        # scripts and `blender -b` keep what they solve, so they converge.
        update_live_objects(scene, depsgraph, may_defer=True, interactive=scheduler.interactive())


@persistent
def on_frame_change(scene, depsgraph):
    note_geometry_updates(depsgraph)
    if paused():
        return
    with handlers_paused():
        # Cold and converged: a rendered frame must not depend on the frames before it.
        update_live_objects(scene, depsgraph, warm_start=False)


def on_live_switched():
    """Catch up every live object (handle Empties moved while Live was off, a mode switched).

    Solves what moved and refreshes each object's status: an object back in
    Object Mode loses the Edit Mode one.
    """
    if paused():
        return
    with handlers_paused():
        for obj in bound.objects():
            if scheduler.is_live(obj):
                scheduler.update(obj, None)


def _subscribe_to_live():
    bpy.msgbus.clear_by_owner(_SUBSCRIPTION_OWNER)
    for key in ((LaplaceDeformSettings, "live"), (bpy.types.Object, "mode")):
        bpy.msgbus.subscribe_rna(
            key=key, owner=_SUBSCRIPTION_OWNER, args=(), notify=on_live_switched
        )


@persistent
def on_data_reloaded(*_args):
    scheduler.reset()
    session.clear()
    bound.clear()


@persistent
def on_file_loaded(*_args):
    on_data_reloaded()
    _subscribe_to_live()


_HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
    (bpy.app.handlers.frame_change_post, on_frame_change),
    (bpy.app.handlers.load_post, on_file_loaded),
    (bpy.app.handlers.undo_post, on_data_reloaded),
    (bpy.app.handlers.redo_post, on_data_reloaded),
)


def _same_handler(registered, handler):
    # After reloading the add-on the function objects differ; match by name too.
    return registered is handler or (
        getattr(registered, "__module__", None) == handler.__module__
        and getattr(registered, "__name__", None) == handler.__name__
    )


def register():
    unregister()  # never twice, even after an add-on reload
    for handler_list, handler in _HANDLERS:
        handler_list.append(handler)
    _subscribe_to_live()


def unregister():
    for handler_list, handler in _HANDLERS:
        for registered in [item for item in handler_list if _same_handler(item, handler)]:
            handler_list.remove(registered)
    bpy.msgbus.clear_by_owner(_SUBSCRIPTION_OWNER)
    scheduler.reset()
    session.clear()
    bound.clear()
