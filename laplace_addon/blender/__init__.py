"""The Blender layer: settings, preferences, operators, panel and handlers.

Imports ``bpy``; ``laplace_addon.core`` never does. This package imports
nothing itself: ``register`` imports the UI modules (properties, preferences,
operators, panels, handlers), so that ``blender.mesh_io`` (which the command
line uses) and the bpy-free ``blender.roles`` load alone. ``unregister`` undoes
exactly what ``register`` did, in reverse order, and does nothing when nothing
is registered, so Blender's own unregister and the ``atexit`` one never clash.

The modules (see also the README's developer section):

- ``api``: the scripting API: ``deform_object``, ``bind``, ``unbind``, ``reset``, ``apply``,
  ``apply_as_shape_key``;
- ``shape_keys``: the output as a "Laplace" shape key, for meshes with shape keys;
- ``distortion``: the per-vertex distortion attributes, and showing them;
- ``lifecycle``: what those do to a bound object, and the live solve;
- ``stored``: every key written into a ``.blend``, and ``read``, its one check;
- ``session``: the factored bindings of this session (what cannot be stored);
- ``bound``: which objects are bound, so updates visit only those;
- ``roles``: per-vertex role codes ↔ index sets (no ``bpy``);
- ``poses``: the handles' Empty poses and the motions they ask for;
- ``options``: settings and preferences → ``core.options.DeformOptions``;
- ``checks``, ``errors``: the shared checks and ``DeformError``;
- ``mesh_io``: numpy ↔ mesh data (positions, attributes, groups, signatures);
- ``properties``, ``preferences``, ``operators``, ``panels``: the UI;
- ``handlers``, ``scheduler``, ``guard``: when live solves run.
"""

import atexit

_registered = None  # the (classes, handlers module) that register() registered


def register():
    """Register the settings, preferences, operators, panel and handlers (once)."""
    global _registered
    import bpy

    from . import handlers, operators, panels, preferences, properties

    unregister()  # a second register() replaces the first, it never stacks
    classes = (*properties.CLASSES, *preferences.CLASSES, *operators.CLASSES, *panels.CLASSES)
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.laplace_deform = bpy.props.PointerProperty(
        type=properties.LaplaceDeformSettings, name="Laplacian Deform"
    )
    handlers.register()
    _registered = (classes, handlers)
    # The bpy 4.2 module crashes at interpreter exit while Python classes or
    # handlers are still registered; atexit runs last-in first-out, so this
    # runs before bpy's own exit. (Blender itself unregisters add-ons on quit.)
    atexit.register(unregister)


def unregister():
    """Undo ``register``; a no-op when it is not registered (twice, or at exit after disable)."""
    global _registered
    atexit.unregister(unregister)
    if _registered is None:
        return
    import bpy

    classes, handlers = _registered
    _registered = None
    handlers.unregister()
    if "laplace_deform" in bpy.types.Object.bl_rna.properties:
        del bpy.types.Object.laplace_deform
    for cls in reversed(classes):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
