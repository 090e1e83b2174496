"""Helpers for the command-line tests: generated meshes, the shared meshes, a CLI runner."""

from pathlib import Path

import numpy as np

from tests.meshes import obj_bytes  # noqa: F401  (re-exported for the CLI tests)
from tests.subprocesses import REPOSITORY, run_python


def run_cli(*arguments, cwd=None):
    """``python -m laplace_addon deform …`` in a fresh interpreter (bpy state stays apart)."""
    return run_python("-m", "laplace_addon", "deform", *arguments, cwd=cwd or REPOSITORY)


def read_obj_vertices(path):
    """(n, 3) float64 of every ``v`` line in `path`, in file order (independent of the CLI)."""
    lines = Path(path).read_text().splitlines()
    return np.array([line.split()[1:4] for line in lines if line.startswith("v ")], dtype=float)


_BLENDER_READER = """
import sys, numpy as np, bpy
from laplace_addon.blender import mesh_io
path, name, out = sys.argv[1:4]
if path.endswith('.blend'):
    bpy.ops.wm.open_mainfile(filepath=path)
else:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    importer = {'ply': bpy.ops.wm.ply_import, 'stl': bpy.ops.wm.stl_import}[path[-3:]]
    importer(filepath=path, forward_axis='Y', up_axis='Z')
obj = bpy.data.objects[name] if name else next(o for o in bpy.data.objects if o.type == 'MESH')
vertices = mesh_io.read_positions(obj.data) if len(obj.data.vertices) else np.empty((0, 3))
np.savez(out, vertices=vertices, faces=len(obj.data.polygons))
"""


def blender_mesh(path, object_name="", scratch=None):
    """(positions (n, 3), polygon count) of a mesh file as Blender reads it, in a subprocess."""
    scratch = Path(scratch or Path(path).parent)
    out = scratch / "read_back.npz"
    result = run_python("-c", _BLENDER_READER, path, object_name, out)
    assert result.returncode == 0, result.stderr[-2000:]
    data = np.load(out)
    return data["vertices"], int(data["faces"])


_BLEND_WRITER = """
import sys, numpy as np, bpy, bmesh
from laplace_addon.blender import mesh_io
obj_path, blend_path, flags = sys.argv[1:4]
bpy.ops.wm.read_factory_settings(use_empty=True)
data = np.load(obj_path)
mesh = bpy.data.meshes.new('tube')
mesh.from_pydata(data['vertices'].tolist(), [], data['faces'].tolist())
# Attributes whose names vertex groups may share: a UV map, a face flag.
mesh.uv_layers.new(name='UVMap')
if 'sharp_face' not in mesh.attributes:
    mesh.attributes.new('sharp_face', 'BOOLEAN', 'FACE')
obj = bpy.data.objects.new('Tube', mesh)
bpy.context.scene.collection.objects.link(obj)
if 'other' in flags:
    other = bpy.data.objects.new('Other', bpy.data.meshes.new('other'))
    bpy.context.scene.collection.objects.link(other)
names = [name for name in data.files if name not in ('vertices', 'faces', 'edit_lift')] + ['empty']
if 'edit' in flags:
    # Groups made and filled, and every vertex moved, in Edit Mode: the file holds
    # what the save flushed from the edit mesh.
    for name in names:
        obj.vertex_groups.new(name=name)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    edit = bmesh.from_edit_mesh(mesh)
    deform = edit.verts.layers.deform.verify()
    edit.verts.ensure_lookup_table()
    for name in names[:-1]:
        for index in data[name].tolist():
            edit.verts[index][deform][obj.vertex_groups[name].index] = 1.0
    for vertex in edit.verts:
        vertex.co.z += float(data['edit_lift'])
    bmesh.update_edit_mesh(mesh)
else:
    for name in names:
        mesh_io.set_vertex_group(obj, name, data[name] if name in data else [])
if 'keys' in flags:
    obj.shape_key_add(name='Basis', from_mix=False)
    widen = obj.shape_key_add(name='Widen', from_mix=False)
    widen.data.foreach_set('co', (data['vertices'] + [0.4, 0.0, 0.0]).ravel().astype(np.float32))
    widen.value = 0.5
bpy.ops.wm.save_as_mainfile(filepath=blend_path)
"""


def write_blend(path, vertices, faces, groups, other_object=True, edit_lift=None, shape_keys=False):
    """A .blend with mesh object 'Tube' (vertex groups `groups` plus an empty one) and 'Other'.

    The mesh has a UV map 'UVMap' and a face attribute 'sharp_face'. Without
    `other_object` 'Tube' is the file's only object. With `edit_lift` the file is
    saved in Edit Mode, its groups filled and every vertex lifted by `edit_lift`
    in z in Edit Mode (so only the save's flush puts them in the mesh data).
    With `shape_keys` the mesh has a Basis and a key 'Widen' at value 0.5 that
    moves every vertex by +0.4 in x.
    """
    data = Path(path).with_suffix(".npz")
    extra = {} if edit_lift is None else {"edit_lift": edit_lift}
    np.savez(data, vertices=vertices, faces=faces, **groups, **extra)
    flags = (
        ",".join(
            flag
            for flag, wanted in (
                ("other", other_object),
                ("edit", edit_lift is not None),
                ("keys", shape_keys),
            )
            if wanted
        )
        or "none"
    )
    result = run_python("-c", _BLEND_WRITER, data, path, flags)
    assert result.returncode == 0, result.stderr[-2000:]
    return path
