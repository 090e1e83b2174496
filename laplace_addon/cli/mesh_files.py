"""Mesh files in and out for the command line: OBJ with numpy, the rest through ``bpy``.

OBJ is read and rewritten by :mod:`.obj_text` so that vertex ``i`` is the
file's ``i``-th ``v`` line (Blender's importer drops unused vertices and splits
objects). PLY, STL and ``.blend`` go through Blender's own importers, exporters
and file loading, with ``forward_axis='Y', up_axis='Z'`` so that no axis
conversion happens: coordinates in the output are those of the input's space
(handle motion acts in a ``.blend`` object's local space; exporting that object
applies its transform, as Blender's exporters always do). PLY keeps its vertex
order; STL stores no shared vertices, so its vertices are those Blender's
importer merges.

``bpy`` is imported on first use, so the OBJ-to-OBJ path and the pure modules
never pay for it.
"""

from pathlib import Path

import numpy as np

from ..io import obj_text, ply_vertices
from ..io.console import quiet_output


class MeshFileError(ValueError):
    """A mesh file or object that cannot be read or used; the message says why."""


def _bpy():
    with quiet_output():
        import bpy
    return bpy


def _operator_message(error):
    """Blender's "Error: …" RuntimeError text without the prefix and trailing newline."""
    text = str(error).strip()
    return text.removeprefix("Error: ").splitlines()[0] if text else type(error).__name__


def y_up_to_blender(positions):
    """(n, 3) Y-up file coordinates (x, y, z) in Blender's Z-up frame: (x, −z, y)."""
    positions = np.asarray(positions, dtype=np.float64)
    return np.stack([positions[:, 0], -positions[:, 2], positions[:, 1]], axis=1)


def _check_ply_vertices(path):
    """Raise ``MeshFileError`` unless every coordinate in the PLY file `path` is finite.

    Blender's importer reads NaN and infinity as 0, so the file is read again
    here (``ply_vertices``): NaN is refused in a PLY as in an OBJ.
    """
    try:
        positions = ply_vertices.read_ply_positions(path)
    except ply_vertices.PlyError as error:
        raise MeshFileError(str(error)) from None
    bad = np.flatnonzero(~np.isfinite(positions).all(axis=1))
    if len(bad):
        raise MeshFileError(
            f"{path}: {len(bad)} of {len(positions)} vertices have a NaN or infinite coordinate "
            f"(first: vertex {int(bad[0])}), which Blender's importer would read as 0"
        )


def _leave_edit_modes(bpy):
    """Bring every object of the opened file that is in another mode to Object Mode.

    A file saved in Edit Mode opens in it. Its mesh data are what the save
    flushed from the edit mesh, so they are the file's shape; but while the
    edit mesh exists, ``mesh.attributes`` lists its layers instead, and saving
    flushes it over any position written to the mesh. Leaving Edit Mode
    writes the edit mesh back unchanged and drops it.
    """
    for obj in bpy.context.view_layer.objects:
        if obj.mode != "OBJECT":
            with bpy.context.temp_override(active_object=obj, object=obj):
                bpy.ops.object.mode_set(mode="OBJECT")


class MeshSource:
    """A deformable mesh read from a file: rest positions, triangles, and where it came from.

    vertices : (n, 3) float64 in the file's (or object's local) coordinates
    triangles : (m, 3) int64
    """

    # The source whose file Blender's session holds now: loading another replaces it.
    _in_session = None

    def __init__(self, path, object_name=None):
        self.path = Path(path)
        self.format = self.path.suffix.lower()
        self.requested_object = object_name
        self.object_name = None
        self.obj = None
        if not self.path.is_file():
            raise MeshFileError(f"{self.path}: no such file")
        if self.format == ".obj":
            self.obj = obj_text.read_obj(self.path)
            self.vertices = self.obj.vertices
            self.triangles = self.obj.triangles()
        else:
            self._load_blender()
            obj = self.blender_object()
            from ..blender import mesh_io, shape_keys

            # A mesh with shape keys deforms from its Basis, as in Blender.
            self.vertices = shape_keys.reference_positions(obj)
            self.triangles = mesh_io.loop_triangles(obj.data)
            if self.format == ".ply":
                _check_ply_vertices(self.path)
        if len(self.triangles) == 0:
            raise MeshFileError(f"{self.path}: the mesh has no faces")

    # Blender side ----------------------------------------------------------

    def _load_blender(self):
        """Make this file's mesh the one object of Blender's session (or open the .blend)."""
        bpy = _bpy()
        try:
            with quiet_output():
                if self.format == ".blend":
                    bpy.ops.wm.open_mainfile(filepath=str(self.path), load_ui=False)
                    _leave_edit_modes(bpy)
                else:
                    bpy.ops.wm.read_factory_settings(use_empty=True)
                    if self.format == ".obj":
                        self._obj_into_blender(bpy)
                    elif self.format == ".ply":
                        bpy.ops.wm.ply_import(
                            filepath=str(self.path), forward_axis="Y", up_axis="Z"
                        )
                    else:
                        bpy.ops.wm.stl_import(
                            filepath=str(self.path), forward_axis="Y", up_axis="Z"
                        )
        except RuntimeError as error:
            raise MeshFileError(f"{self.path}: {_operator_message(error)}") from None
        self.object_name = self._pick_object(bpy)
        MeshSource._in_session = self

    def _obj_into_blender(self, bpy):
        """A Blender mesh built from the parsed OBJ, vertex for vertex (no UVs or materials)."""
        mesh = bpy.data.meshes.new(self.path.stem)
        mesh.vertices.add(len(self.obj.vertices))
        mesh.loops.add(len(self.obj.polygon_corners))
        mesh.polygons.add(len(self.obj.polygon_sizes))
        mesh.attributes["position"].data.foreach_set(
            "vector", self.obj.vertices.astype(np.float32).ravel()
        )
        mesh.loops.foreach_set("vertex_index", self.obj.polygon_corners.astype(np.int32))
        starts = np.cumsum(self.obj.polygon_sizes) - self.obj.polygon_sizes
        mesh.polygons.foreach_set("loop_start", starts.astype(np.int32))
        mesh.update()
        obj = bpy.data.objects.new(self.path.stem, mesh)
        bpy.context.scene.collection.objects.link(obj)

    def _pick_object(self, bpy):
        meshes = [obj for obj in bpy.data.objects if obj.type == "MESH"]
        if self.requested_object is not None:
            obj = bpy.data.objects.get(self.requested_object)
            if obj is None or obj.type != "MESH":
                names = ", ".join(sorted(o.name for o in meshes)) or "none"
                raise MeshFileError(
                    f"{self.path}: no mesh object {self.requested_object!r} (meshes: {names})"
                )
        elif len(meshes) == 1:
            obj = meshes[0]
        elif not meshes:
            raise MeshFileError(f"{self.path}: no mesh in the file")
        else:
            names = ", ".join(sorted(o.name for o in meshes))
            raise MeshFileError(f"{self.path}: several meshes ({names}); choose one with --object")
        if obj.data.is_editmode:
            raise MeshFileError(
                f"{self.path}: object {obj.name!r} stays in Edit Mode: open the file in Blender, "
                "switch to Object Mode and save it"
            )
        return obj.name

    def blender_object(self):
        """This source's object in Blender's session, reloaded if another file replaced it."""
        if MeshSource._in_session is not self:
            self._load_blender()
        return _bpy().data.objects[self.object_name]

    def vertex_group(self, name, role):
        """Sorted int64 indices of the vertices in vertex group `name` (``.blend`` input)."""
        from ..blender import mesh_io

        obj = self.blender_object()
        if name not in obj.vertex_groups:
            groups = ", ".join(group.name for group in obj.vertex_groups) or "none"
            raise MeshFileError(
                f"{self.path}: {role} {name!r} is neither a file nor a vertex group of "
                f"{obj.name!r} (groups: {groups})"
            )
        indices = mesh_io.vertex_group_indices(obj, name)
        if len(indices) == 0:
            raise MeshFileError(f"{self.path}: {role} vertex group {name!r} is empty")
        return indices

    # Writing ---------------------------------------------------------------

    def stores_single(self, path):
        """Whether a write to `path` goes through Blender, which stores single precision
        (OBJ to OBJ alone is text of double precision)."""
        return not (Path(path).suffix.lower() == ".obj" and self.format == ".obj")

    def write(self, positions, path, y_up=False):
        """Write the mesh with `positions` (n, 3) to `path`, its format chosen by extension.

        With `y_up`, mesh files count as Y-up (Blender's importer default) and are
        turned to Blender's Z-up where they enter a ``.blend``, and back where
        they leave one; mesh to mesh and ``.blend`` to ``.blend`` never convert.
        """
        path = Path(path)
        target = path.suffix.lower()
        into_blend = target == ".blend" and self.format != ".blend"
        out_of_blend = self.format == ".blend" and target != ".blend"
        if y_up and into_blend:
            positions = y_up_to_blender(positions)
        if not self.stores_single(path):
            path.write_bytes(obj_text.obj_with_positions(self.obj, positions))
            return
        bpy = _bpy()
        obj = self.blender_object()
        from ..blender import mesh_io, shape_keys

        # Into the "Laplace" shape key for a mesh with keys (the others blend on
        # top, as the extension does), else into the vertex positions.
        shape_keys.write(obj, positions)
        if target != ".blend" and obj.data.shape_keys is not None:
            # Exporters read the vertex positions, not the keys: give them the blend
            # Blender shows (this session is never saved).
            blended = shape_keys.blended_positions(obj, bpy.context.evaluated_depsgraph_get())
            mesh_io.write_positions(obj.data, blended)
        for other in bpy.context.view_layer.objects:
            other.select_set(False)
        obj.select_set(True)
        bpy.context.view_layer.objects.active = obj
        # Blender's exporters undo its Y-up import convention with forward -Z, up Y.
        if y_up and out_of_blend:
            axes = {"forward_axis": "NEGATIVE_Z", "up_axis": "Y"}
        else:
            axes = {"forward_axis": "Y", "up_axis": "Z"}
        try:
            with quiet_output():
                if target == ".blend":
                    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
                elif target == ".obj":
                    bpy.ops.wm.obj_export(
                        filepath=str(path),
                        export_selected_objects=True,
                        apply_modifiers=False,
                        export_materials=False,
                        **axes,
                    )
                elif target == ".ply":
                    # Per-corner UVs and normals would split vertices and renumber them.
                    bpy.ops.wm.ply_export(
                        filepath=str(path),
                        export_selected_objects=True,
                        apply_modifiers=False,
                        export_uv=False,
                        export_normals=False,
                        **axes,
                    )
                else:
                    bpy.ops.wm.stl_export(
                        filepath=str(path),
                        export_selected_objects=True,
                        apply_modifiers=False,
                        **axes,
                    )
        except RuntimeError as error:
            raise OSError(f"{path}: {_operator_message(error)}") from None
        # Blender's exporters and save_as_mainfile report no short write (a full
        # disk, a file-size limit): check what is on disk before it replaces anything.
        verify_written(path, obj)


def verify_written(path, obj):
    """Raise ``OSError`` unless `path` holds a whole file of its format for mesh object `obj`.

    STL (binary): exactly 84 + 50 bytes per triangle of its header's count.
    PLY (binary): the header's vertex and face counts are the mesh's, and the
    size is what those records take. OBJ: reads back with this package's reader
    to the mesh's vertex count. ``.blend`` (compressed or not): Blender reads its
    list of objects back, and `obj` is in it.
    """
    path = Path(path)
    mesh = obj.data
    target = path.suffix.lower()
    if not path.is_file():
        raise OSError(f"{path}: Blender wrote nothing")
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(4096)
    if target == ".stl":
        whole = size >= 84 and size == 84 + 50 * int.from_bytes(head[80:84], "little")
    elif target == ".ply":
        whole = _ply_size(head, mesh) == size
    elif target == ".obj":
        try:
            whole = len(obj_text.read_obj(path).vertices) == len(mesh.vertices)
        except obj_text.ObjError:
            whole = False
    else:
        whole = obj.name in _blend_objects(path)
    if not whole:
        raise OSError(f"{path}: the file was not written completely (disk full or a size limit?)")


def _blend_objects(path):
    """The object names a ``.blend`` holds, read without loading it (none if it is unreadable)."""
    bpy = _bpy()
    try:
        with quiet_output(), bpy.data.libraries.load(str(path)) as (contents, _):
            return list(contents.objects)
    except OSError:
        return []


_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
    "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip


def _ply_size(head, mesh):
    """The byte size a binary PLY with `head` must have for `mesh`, or -1 if it cannot."""
    end = head.find(b"end_header\n")
    if end < 0 or b"format binary" not in head[:end]:
        return -1
    size = end + len(b"end_header\n")
    counts = {"vertex": len(mesh.vertices), "face": len(mesh.polygons)}
    corners = len(mesh.loops)
    element = None
    for words in (line.split() for line in head[:end].decode("ascii", "replace").splitlines()):
        if words[:1] == ["element"] and len(words) == 3:
            element = words[1]
            if counts.get(element) != int(words[2]):
                return -1
        elif words[:1] == ["property"] and element in counts:
            if words[1] == "list" and element == "face":
                size += counts["face"] * _PLY_SIZES[words[2]] + corners * _PLY_SIZES[words[3]]
            elif words[1] in _PLY_SIZES:
                size += counts[element] * _PLY_SIZES[words[1]]
            else:
                return -1
    return size
