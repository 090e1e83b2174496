"""Headless Workbench renders for the demo and the reproduction scripts.

Workbench needs no GPU ray tracing and runs under the ``bpy`` module without a
display; cavity shading brings out the surface detail the methods differ in.
"""

import bpy
import numpy as np
from mathutils import Vector

from laplace_addon.blender import mesh_io
from laplace_addon.io.console import quiet_output

# Point colours: free vertices grey, anchors blue, handles orange.
FREE, ANCHOR, HANDLE = (0.72, 0.72, 0.72, 1.0), (0.25, 0.45, 0.85, 1.0), (0.95, 0.55, 0.15, 1.0)


def workbench(scene, width, height, samples="8"):
    """Set `scene` to render `width` × `height` PNGs with Workbench, studio light and cavity."""
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 100  # small files for the README
    scene.render.film_transparent = False
    scene.display.render_aa = samples
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = "VERTEX"
    shading.show_cavity = True
    shading.cavity_type = "BOTH"
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.color = (1.0, 1.0, 1.0)


def camera(scene, location, target, ortho_scale=None, lens=50.0):
    """Add (or reuse) the scene camera at `location` looking at `target`."""
    if scene.camera is None:
        data = bpy.data.cameras.new("Camera")
        scene.camera = bpy.data.objects.new("Camera", data)
        scene.collection.objects.link(scene.camera)
    cam = scene.camera
    cam.location = location
    direction = Vector(target) - Vector(location)
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    if ortho_scale is not None:
        cam.data.type = "ORTHO"
        cam.data.ortho_scale = ortho_scale
    else:
        cam.data.type = "PERSP"
        cam.data.lens = lens
    return cam


def color_roles(obj, anchors, handle):
    """Colour `obj`'s vertices by role in a point colour attribute that Workbench shows."""
    mesh = obj.data
    colors = np.tile(np.array(FREE, dtype=np.float32), (len(mesh.vertices), 1))
    colors[anchors] = ANCHOR
    colors[handle] = HANDLE
    attribute = mesh.color_attributes.get("roles") or mesh.color_attributes.new(
        "roles", "FLOAT_COLOR", "POINT"
    )
    attribute.data.foreach_set("color", colors.ravel())
    mesh.color_attributes.active_color = attribute


def _text_mesh(text, size, color):
    """A flat text mesh in its local XY plane, coloured by a point colour attribute.

    Workbench colours by the point colour attribute, which a text curve lacks,
    so the text is turned into a mesh that carries one.
    """
    curve = bpy.data.curves.new(f"label {text}", "FONT")
    curve.body = text
    curve.size = size
    curve.align_x = "CENTER"
    source = bpy.data.objects.new(f"label {text}", curve)
    bpy.context.scene.collection.objects.link(source)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(source.evaluated_get(depsgraph))
    bpy.data.objects.remove(source)
    bpy.data.curves.remove(curve)
    attribute = mesh.color_attributes.new("roles", "FLOAT_COLOR", "POINT")
    attribute.data.foreach_set("color", np.tile(np.float32(color), len(mesh.vertices)))
    mesh.color_attributes.active_color = attribute
    return mesh


def label(scene, text, location, size=0.35, color=(0.15, 0.15, 0.15, 1.0)):
    """Flat dark text facing -Y (the cameras here look along +Y)."""
    obj = bpy.data.objects.new(f"label {text}", _text_mesh(text, size, color))
    obj.location = location
    obj.rotation_euler = (np.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(obj)
    return obj


def camera_label(scene, text, color=(0.15, 0.15, 0.15, 1.0)):
    """Text at the bottom of the (orthographic) camera's view, whatever it looks at."""
    cam = scene.camera
    size = cam.data.ortho_scale
    height = size * scene.render.resolution_y / scene.render.resolution_x
    obj = bpy.data.objects.new(f"label {text}", _text_mesh(text, 0.07 * size, color))
    obj.parent = cam
    obj.location = (0.0, -0.44 * height, -cam.data.clip_start - 0.01 * size)
    scene.collection.objects.link(obj)
    return obj


def render(scene, path):
    """Render `scene` to the PNG `path`."""
    scene.render.filepath = str(path)
    # Also hides headless EGL probing: Blender tries GPU contexts before its
    # fallback, and renders succeed regardless.
    with quiet_output():
        bpy.ops.render.render(write_still=True)
    return path


def pixel_box(scene, obj, indices, margin=4):
    """The (x0, y0, x1, y1) pixel box, top-left origin, of `obj`'s vertices `indices`."""
    positions = mesh_io.read_positions(obj.data)[indices]
    width, height = scene.render.resolution_x, scene.render.resolution_y
    cam = scene.camera
    projection = np.array(
        cam.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=width, y=height)
    )
    to_clip = projection @ np.array(cam.matrix_world.inverted()) @ np.array(obj.matrix_world)
    clip = np.c_[positions, np.ones(len(positions))] @ to_clip.T
    ndc = clip[:, :2] / clip[:, 3:]
    x = (ndc[:, 0] + 1) / 2 * width
    y = (1 - ndc[:, 1]) / 2 * height
    return [
        int(max(x.min() - margin, 0)),
        int(max(y.min() - margin, 0)),
        int(min(x.max() + margin, width)),
        int(min(y.max() + margin, height)),
    ]


def mesh_object(scene, name, vertices, triangles):
    """A new mesh object from (n, 3) positions and (m, 3) triangles, in vertex order."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.loops.add(3 * len(triangles))
    mesh.polygons.add(len(triangles))
    mesh.attributes["position"].data.foreach_set(
        "vector", np.asarray(vertices, dtype=np.float32).ravel()
    )
    mesh.loops.foreach_set("vertex_index", np.asarray(triangles, dtype=np.int32).ravel())
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * len(triangles), 3, dtype=np.int32))
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    return obj


def fit_camera(scene, points, direction, up=(0.0, 0.0, 1.0), margin=1.15):
    """An orthographic camera looking along `direction` that frames all `points` (k, 3)."""
    points = np.asarray(points, dtype=np.float64)
    forward = np.asarray(direction, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    center = (points.max(axis=0) + points.min(axis=0)) / 2
    extent_x = np.ptp(points @ right)
    extent_y = np.ptp(points @ true_up)
    aspect = scene.render.resolution_x / scene.render.resolution_y
    size = margin * max(extent_x, extent_y * aspect)
    distance = 4 * float(np.ptp(points, axis=0).max()) + 1.0
    cam = camera(scene, tuple(center - distance * forward), tuple(center), ortho_scale=size)
    # Aim with the requested up vector (to_track_quat picks its own roll otherwise).
    rotation = np.stack([right, true_up, -forward], axis=1)
    cam.matrix_world = _matrix(rotation, center - distance * forward)
    cam.data.clip_end = 2 * distance + size
    return cam


def _matrix(rotation, location):
    from mathutils import Matrix

    matrix = np.identity(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = location
    return Matrix(matrix.tolist())


def read_png(path):
    """(height, width, 3) float32 RGB of a PNG, top row first."""
    image = bpy.data.images.load(str(path))
    try:
        width, height = image.size
        values = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(values)
    finally:
        bpy.data.images.remove(image)
    return values.reshape(height, width, 4)[::-1, :, :3]


def write_png(pixels, path):
    """Save (height, width, 3) float RGB, top row first, as a PNG."""
    height, width = pixels.shape[:2]
    image = bpy.data.images.new("sheet", width, height, alpha=False)
    try:
        rgba = np.ones((height, width, 4), dtype=np.float32)
        rgba[:, :, :3] = pixels
        image.pixels.foreach_set(rgba[::-1].ravel())
        image.filepath_raw = str(path)
        image.file_format = "PNG"
        image.save()
    finally:
        bpy.data.images.remove(image)
    return path


def contact_sheet(rows, path, gap=6):
    """Tile equally sized PNGs (a list of rows of paths) into one PNG with white gaps."""
    tiles = [[read_png(cell) for cell in row] for row in rows]
    height, width = tiles[0][0].shape[:2]
    columns = max(len(row) for row in tiles)
    sheet = np.ones(
        (len(tiles) * (height + gap) - gap, columns * (width + gap) - gap, 3), dtype=np.float32
    )
    for r, row in enumerate(tiles):
        for c, tile in enumerate(row):
            y, x = r * (height + gap), c * (width + gap)
            sheet[y : y + height, x : x + width] = tile
    return write_png(sheet, path)


def shapes_row(name, shapes, triangles, anchors, handle, out, direction, up, size):
    """Render each of `shapes` ({title: (n, 3) positions}) alone, one camera framing them all.

    Anchors and handle are coloured; each picture is ``out/{name}_{title}.png``
    with ``name: title`` written at the bottom. Returns the paths in order.
    """
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    workbench(scene, *size)
    scene.view_settings.view_transform = "Standard"
    fit_camera(scene, np.concatenate(list(shapes.values())), direction, up=up, margin=1.3)
    paths = []
    for title, positions in shapes.items():
        obj = mesh_object(scene, f"{name} {title}", positions, triangles)
        color_roles(obj, anchors, handle)
        text = camera_label(scene, f"{name}: {title}")
        paths.append(render(scene, out / f"{name}_{title}.png"))
        bpy.data.objects.remove(obj)
        bpy.data.objects.remove(text)
    return paths
