"""Sample meshes built from what Blender ships, with their anchor and handle vertex groups.

Each builder adds one mesh object to the current scene and returns
``(object, anchors, handle)``, the two index arrays also stored as the vertex
groups ``anchors`` and ``handle``. Selections are made from the rest
coordinates with numpy, so they do not depend on Blender's vertex order.
"""

import bpy
import numpy as np

from laplace_addon.blender import mesh_io


def _finish(obj, anchors, handle):
    mesh_io.set_vertex_group(obj, "anchors", anchors)
    mesh_io.set_vertex_group(obj, "handle", handle)
    return obj, anchors, handle


def _add_primitive(operator, name, **options):
    operator(**options)
    obj = bpy.context.object
    obj.name = obj.data.name = name
    return obj


def _apply_subdivision(obj, levels):
    modifier = obj.modifiers.new("subdivide", "SUBSURF")
    modifier.levels = modifier.render_levels = levels
    with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj]):
        bpy.ops.object.modifier_apply(modifier=modifier.name)


def suzanne_face(levels=2):
    """Suzanne subdivided `levels` times; anchors: the chin, handle: the top of the skull.

    Tilting the skull is a large rotation of the face between them: the
    report's naive method keeps the eyes' details in their rest orientation,
    which is what the demo shows.
    """
    obj = _add_primitive(bpy.ops.mesh.primitive_monkey_add, "Suzanne", size=2.0)
    _apply_subdivision(obj, levels)
    positions = mesh_io.read_positions(obj.data)
    anchors = np.flatnonzero(positions[:, 2] < SUZANNE_CHIN)
    handle = np.flatnonzero((positions[:, 2] > 0.4) & (np.abs(positions[:, 0]) < 0.8))
    return _finish(obj, anchors, handle)


# Height below which Suzanne's vertices are anchors (her chin and mouth).
SUZANNE_CHIN = -0.35


def suzanne_pivot(positions):
    """The point above the chin about which the demo tilts Suzanne's head."""
    return np.array([0.0, float(positions[:, 1].mean()), SUZANNE_CHIN])


def twist_bar(cross=4, segments=40):
    """A 0.4 × 0.4 × 4 bar of near-square quads; anchors: the bottom end, handle: the top end.

    `cross` quads across each side and `segments` along it: a cube subdivided
    evenly, stretched, then cut again along its length only, so the quads stay
    square and the cotangent weights well conditioned.
    """
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=cross - 1, use_grid_fill=True)
    bmesh.ops.scale(bm, vec=(0.4, 0.4, 4.0), verts=bm.verts[:])
    # A fixed-size primitive (a few hundred edges): picking the lengthwise ones in Python is fine.
    lengthwise = [edge for edge in bm.edges if abs(edge.verts[0].co.z - edge.verts[1].co.z) > 1e-6]
    bmesh.ops.subdivide_edges(bm, edges=lengthwise, cuts=segments // cross - 1, use_grid_fill=True)
    mesh = bpy.data.meshes.new("Bar")
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new("Bar", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    positions = mesh_io.read_positions(mesh)
    anchors = np.flatnonzero(positions[:, 2] < -1.99)
    handle = np.flatnonzero(positions[:, 2] > 1.99)
    return _finish(obj, anchors, handle)


def bumpy_plane(subdivisions=80, bumps=6, height=0.06):
    """A 4 × 4 grid with a field of bumps; anchors: the border, handle: a central disk."""
    obj = _add_primitive(
        bpy.ops.mesh.primitive_grid_add,
        "BumpyPlane",
        x_subdivisions=subdivisions,
        y_subdivisions=subdivisions,
        size=4.0,
    )
    positions = mesh_io.read_positions(obj.data)
    x, y = positions[:, 0], positions[:, 1]
    positions[:, 2] = (
        height * np.sin(bumps * np.pi * x / 2) ** 2 * np.sin(bumps * np.pi * y / 2) ** 2
    )
    mesh_io.write_positions(obj.data, positions)
    radius = np.hypot(x, y)
    anchors = np.flatnonzero(np.maximum(np.abs(x), np.abs(y)) > 1.8)
    handle = np.flatnonzero(radius < 0.35)
    return _finish(obj, anchors, handle)


_registered = False


def _register_addon():
    """Register the add-on once per session (as enabling the extension in Blender does).

    Not when Blender has the installed extension enabled: its own copy serves.
    """
    global _registered
    if not _registered and not hasattr(bpy.types.Object, "laplace_deform"):
        import laplace_addon

        laplace_addon.register()
        _registered = True


def rig(obj, empty_location, method="arap", empty_name="Handle", live=True):
    """Give `obj` Laplace settings: anchors and one handle on a new Empty, bound, Live on.

    Rotating or scaling the Empty turns the handle about `empty_location`, so
    put it where the motion should pivot. Returns the Empty.
    """
    _register_addon()
    empty = bpy.data.objects.new(empty_name, None)
    empty.empty_display_type = "ARROWS"
    empty.empty_display_size = 0.5
    empty.location = tuple(np.asarray(empty_location, dtype=float))
    bpy.context.scene.collection.objects.link(empty)
    settings = obj.laplace_deform
    settings.anchor_group = "anchors"
    handle = settings.handles.add()
    handle.vertex_group = "handle"
    handle.empty = empty
    settings.method = method
    bpy.context.view_layer.update()
    with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj]):
        bpy.ops.laplace.bind()
    settings.live = live
    return empty
