"""Application handlers: the live solve, and dropping session caches when data reloads.

- ``depsgraph_update_post`` and ``frame_change_post``: re-solve each bound,
  live mesh object whose handle Empties moved (``binding.solve_live``
  compares matrices with a tolerance, so the updates our own writes cause,
  saves and no-op updates cost no solve). Synchronous: ``bpy.app.timers`` do
  not run under the ``bpy`` module, and renders with ``blender -b -a`` need the
  mesh deformed before the frame is drawn.
- ``load_post``, ``undo_post``, ``redo_post``: Python references and the
  factorizations may no longer match the data; drop them all. The next update
  that needs one rebinds from what the file stores.

All are ``@persistent`` so that loading a file keeps them.
"""

import bpy
from bpy.app.handlers import persistent

from . import binding, session
from .api import DeformError
from .guard import handlers_paused, paused


def live_objects(scene):
    """Mesh objects of `scene` that are bound with Live on."""
    return [
        obj
        for obj in scene.objects
        if obj.type == "MESH" and obj.laplace_deform.is_bound and obj.laplace_deform.live
    ]


def update_live_objects(scene, depsgraph, warm_start=None):
    """Solve every live object whose handles moved; failures go to its panel status."""
    for obj in live_objects(scene):
        try:
            binding.solve_live(obj, depsgraph, warm_start=warm_start)
        except DeformError as error:
            message = str(error)
            if obj.laplace_deform.status != message:
                # Written only on change: a property write triggers another update.
                with handlers_paused():
                    obj.laplace_deform.status = message
                print(f"Laplace: {message}")


def note_geometry_updates(depsgraph):
    """Tell the session which meshes' geometry changed: their topology is checked again."""
    names = set()
    for update in depsgraph.updates:
        if not update.is_updated_geometry:
            continue
        data = update.id
        if isinstance(data, bpy.types.Object):
            data = data.data
        if isinstance(data, bpy.types.Mesh):
            names.add(data.name)
    session.geometry_updated(names)


@persistent
def on_depsgraph_update(scene, depsgraph):
    # Before the pause check: a geometry change made while paused counts too.
    note_geometry_updates(depsgraph)
    if paused():
        return
    with handlers_paused():
        update_live_objects(scene, depsgraph)


@persistent
def on_frame_change(scene, depsgraph):
    note_geometry_updates(depsgraph)
    if paused():
        return
    with handlers_paused():
        # No warm start: a rendered frame must not depend on the frames before it.
        update_live_objects(scene, depsgraph, warm_start=False)


@persistent
def on_data_reloaded(*_args):
    session.clear()


_HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
    (bpy.app.handlers.frame_change_post, on_frame_change),
    (bpy.app.handlers.load_post, on_data_reloaded),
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


def unregister():
    for handler_list, handler in _HANDLERS:
        for registered in [item for item in handler_list if _same_handler(item, handler)]:
            handler_list.remove(registered)
    session.clear()
