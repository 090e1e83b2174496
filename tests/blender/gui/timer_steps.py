"""What the GUI checks share: timer steps that never leave Blender hanging, and their scene.

The checks run as ``blender --python check_*.py``, with this folder put on ``sys.path``.
"""

import importlib
import traceback

import addon_utils
import bpy
import numpy as np

MODULE = "bl_ext.user_default.laplace_deform"
RINGS, SEGMENTS = 100, 200  # the tube: 20,000 vertices


def step(function):
    """`function` as a timer callback: its return value (the interval to the next call, or
    None); any exception is printed with a failing ``LAPLACE-CHECK`` line and quits Blender."""

    def run():
        try:
            return function()
        except Exception:
            traceback.print_exc()
            print("LAPLACE-CHECK failed", flush=True)
            bpy.ops.wm.quit_blender()
        return None

    return run


def positions(obj):
    """The mesh's (n, 3) vertex positions."""
    flat = np.empty(3 * len(obj.data.vertices))
    obj.data.vertices.foreach_get("co", flat)
    return flat.reshape(-1, 3)


def tube(rings=RINGS, segments=SEGMENTS):
    """A tube of radius 1 and height 4 with vertex groups "bottom" and "top" (its end rings)."""
    angles = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    heights = np.linspace(0.0, 4.0, rings)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    vertices = np.concatenate([np.column_stack([ring, np.full(segments, z)]) for z in heights])
    index = np.arange(rings * segments).reshape(rings, segments)
    following = np.roll(index, -1, axis=1)
    quads = np.stack([index[:-1], following[:-1], following[1:], index[1:]], axis=-1)
    mesh = bpy.data.meshes.new("Tube")
    mesh.from_pydata(vertices.tolist(), [], quads.reshape(-1, 4).tolist())
    obj = bpy.data.objects.new("Tube", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.vertex_groups.new(name="bottom").add(index[0].tolist(), 1.0, "REPLACE")
    obj.vertex_groups.new(name="top").add(index[-1].tolist(), 1.0, "REPLACE")
    return obj


def bound_tube(drag_model="iterations", rings=RINGS, segments=SEGMENTS):
    """The installed extension enabled, the scene emptied, and ``tube(rings, segments)`` bound
    with ARAP: the bottom ring anchored, the top ring a handle on the Empty "Handle" at its
    centre.

    Returns (tube, Empty, the extension's ``refinement`` module).
    """
    addon_utils.enable(MODULE, default_set=True)
    refinement = importlib.import_module(MODULE + ".laplace_addon.blender.refinement")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    obj = tube(rings, segments)
    empty = bpy.data.objects.new("Handle", None)
    bpy.context.scene.collection.objects.link(empty)
    empty.location = (0.0, 0.0, 4.0)
    settings = obj.laplace_deform
    settings.anchor_group = "bottom"
    settings.method = "arap"
    settings.drag_model = drag_model
    handle = settings.handles.add()
    handle.vertex_group = "top"
    handle.empty = empty
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.context.view_layer.update()
    with bpy.context.temp_override(object=obj, active_object=obj):
        assert bpy.ops.laplace.bind() == {"FINISHED"}
    return obj, empty, refinement
