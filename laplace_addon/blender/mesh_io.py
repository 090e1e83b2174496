"""Mesh arrays in and out of Blender, vectorized through ``foreach_get``/``foreach_set``.

Positions go through the ``position`` attribute, about 100× faster than
``vertices.foreach_set("co", …)`` on large meshes. Quads and n-gons are solved
on their loop triangles; the mesh keeps its own faces.

Vertex-group weights have no ``foreach_get``: ``vertex_groups_weights`` reads
the deform-weight layer of a ``bmesh`` copy of the mesh, by group index, so a
group is read as itself whatever its name, and no object, modifier or node
tree is created (a temporary object linked to the scene and removed again left
a stale view-layer entry behind).
"""

import functools
import hashlib
import operator

import bpy  # noqa: F401  (Blender's own modules, bmesh among them, load with it)
import numpy as np

# isort: split
import bmesh


def read_positions(mesh):
    """The (n, 3) float64 vertex positions of a ``bpy.types.Mesh``.

    In Edit Mode ``mesh.attributes`` lists the edit mesh's layers, without
    ``position``; the Object-Mode data is then read through ``vertices``.
    """
    buffer = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    position = mesh.attributes.get("position")
    if position is None:
        mesh.vertices.foreach_get("co", buffer)
    else:
        position.data.foreach_get("vector", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def write_positions(mesh, positions):
    """Set the vertex positions of `mesh` from an (n, 3) array and tag it for redraw.

    Returns the float32 coordinates as stored, (3n,).
    """
    buffer = np.ascontiguousarray(positions, dtype=np.float32).ravel()
    if buffer.size != len(mesh.vertices) * 3:
        raise ValueError(
            f"positions for {buffer.size // 3} vertices given to a mesh of {len(mesh.vertices)}"
        )
    mesh.attributes["position"].data.foreach_set("vector", buffer)
    mesh.update()
    return buffer


@functools.lru_cache(maxsize=4)
def _signature_multipliers(count):
    # Odd, so invertible modulo 2⁶⁴: a change of any one word always changes the sum.
    golden, offset = np.uint64(0x9E3779B97F4A7C15), np.uint64(0x632BE59BD9B4E019)
    return (np.arange(count, dtype=np.uint64) * golden + offset) | np.uint64(1)


def positions_signature(positions):
    """A short string that changes whenever any vertex position changes.

    The float32 coordinates as Blender stores them, read as 64-bit words and
    summed with odd position-dependent multipliers modulo 2⁶⁴: integer
    arithmetic, so the same on every machine, and cheaper than a cryptographic
    hash of the same bytes (it runs on every live write). It detects edits;
    it is not meant to withstand deliberate collisions.
    """
    values = np.ascontiguousarray(positions, dtype=np.float32).ravel()
    # Pairs of float32 as one 64-bit word; an odd last value is its own word,
    # added without copying the rest to pad it.
    pairs = values[: values.size - values.size % 2].view(np.uint64)
    multipliers = _signature_multipliers(pairs.size + values.size % 2)
    # One-element arrays, not numpy scalars: array arithmetic wraps modulo 2⁶⁴ silently.
    total = np.zeros(1, dtype=np.uint64)
    if pairs.size:
        total += pairs @ multipliers[: pairs.size]
    if values.size % 2:
        total += values[-1:].view(np.uint32).astype(np.uint64) * multipliers[-1:]
    return f"{values.size}f-{int(total[0]):016x}"


def loop_triangles(mesh):
    """The (m, 3) int64 vertex indices of the mesh's loop triangles."""
    mesh.calc_loop_triangles()
    buffer = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", buffer)
    return buffer.reshape(-1, 3).astype(np.int64)


# Point attributes ----------------------------------------------------------


def read_point_vectors(mesh, name):
    """The (n, 3) float64 values of the FLOAT_VECTOR point attribute `name`, or None."""
    attribute = mesh.attributes.get(name)
    if attribute is None or attribute.domain != "POINT" or attribute.data_type != "FLOAT_VECTOR":
        return None
    buffer = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    attribute.data.foreach_get("vector", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def write_point_vectors(mesh, name, values):
    """Store an (n, 3) array as the FLOAT_VECTOR point attribute `name` (replacing it)."""
    attribute = _fresh_attribute(mesh, name, "FLOAT_VECTOR")
    attribute.data.foreach_set("vector", np.ascontiguousarray(values, dtype=np.float32).ravel())


def read_point_ints(mesh, name):
    """The (n,) int64 values of the INT point attribute `name`, or None."""
    attribute = mesh.attributes.get(name)
    if attribute is None or attribute.domain != "POINT" or attribute.data_type != "INT":
        return None
    buffer = np.empty(len(mesh.vertices), dtype=np.int32)
    attribute.data.foreach_get("value", buffer)
    return buffer.astype(np.int64)


def write_point_ints(mesh, name, values):
    """Store an (n,) integer array as the INT point attribute `name` (replacing it)."""
    attribute = _fresh_attribute(mesh, name, "INT")
    attribute.data.foreach_set("value", np.ascontiguousarray(values, dtype=np.int32))


def remove_attribute(mesh, name):
    """Remove the attribute `name` from `mesh` if it exists."""
    attribute = mesh.attributes.get(name)
    if attribute is not None:
        mesh.attributes.remove(attribute)


def _fresh_attribute(mesh, name, data_type):
    # Re-created rather than overwritten so that a stale attribute of another
    # type or domain (from an older file or a user's edit) cannot get in the way.
    remove_attribute(mesh, name)
    return mesh.attributes.new(name, data_type, "POINT")


def element_counts(mesh):
    """(vertices, edges, face corners, faces) of `mesh`: cheap, and part of its topology."""
    return len(mesh.vertices), len(mesh.edges), len(mesh.loops), len(mesh.polygons)


def topology_signature(mesh):
    """A short string that changes whenever the mesh's vertices, edges or faces change.

    Counts plus a hash of the face corners' vertex indices, so a mesh edited
    to the same counts (a dissolved and re-made face) still differs.
    """
    corners = np.empty(len(mesh.loops), dtype=np.int32)
    # The ".corner_vert" attribute reads ~50× faster than loops' "vertex_index";
    # it is absent in Edit Mode, where the loops still hold the Object-Mode data.
    corner_vert = mesh.attributes.get(".corner_vert")
    if corner_vert is None:
        mesh.loops.foreach_get("vertex_index", corners)
    else:
        corner_vert.data.foreach_get("value", corners)
    starts = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    digest = hashlib.blake2b(corners.tobytes(), digest_size=8)
    digest.update(starts.tobytes())
    return f"{len(mesh.vertices)}v{len(mesh.edges)}e{len(mesh.polygons)}f-{digest.hexdigest()}"


# Vertex groups -------------------------------------------------------------


def vertex_group_weights(obj, name):
    """The (n,) float32 weight of every vertex of mesh object `obj` in vertex group `name`.

    Vertices outside the group weigh 0. Reads the Object-Mode mesh: in Edit Mode
    call ``obj.update_from_editmode()`` first.

    Raises
    ------
    KeyError when `obj` has no vertex group `name`.
    """
    return vertex_groups_weights(obj, [name])[0]


def object_kind(obj):
    """`obj`'s type as Blender names it, with its article: "an Empty object", "a Text object"."""
    kind = obj.bl_rna.properties["type"].enum_items[obj.type].name
    return f"{'an' if kind[0] in 'AEIOU' else 'a'} {kind} object"


def vertex_group_indices(obj, name):
    """The sorted int64 indices of the vertices in group `name` with weight > 0."""
    return np.flatnonzero(vertex_group_weights(obj, name) > 0).astype(np.int64)


def vertex_groups_indices(obj, names):
    """``vertex_group_indices`` for several groups, from one read of the mesh."""
    return [
        np.flatnonzero(weights > 0).astype(np.int64)
        for weights in vertex_groups_weights(obj, names)
    ]


def vertex_groups_weights(obj, names):
    """The (len(names), n) float32 weights of several vertex groups, from one read of the mesh.

    Reads the mesh's deform-weight layer through a ``bmesh`` copy of the
    Object-Mode data, by group index: a group named like an attribute
    (``UVMap``, ``position``, ``sharp_face``) is still read as the group, where
    the name lookup of Geometry Nodes would find the attribute. Nothing is
    added to the file or the scene. The layer has no ``foreach_get``, so each
    vertex's weights are gathered by ``map`` over C-level getters, with no
    Python code run per vertex (about 0.1 s for 100k vertices).

    Raises
    ------
    TypeError when `obj` is not a mesh object; KeyError when a group is missing.
    """
    if obj.type != "MESH":
        raise TypeError(f"object {obj.name!r} is {object_kind(obj)}, not a mesh")
    for name in names:
        if name not in obj.vertex_groups:
            raise KeyError(f"object {obj.name!r} has no vertex group {name!r}")
    vertex_count = len(obj.data.vertices)
    weights = np.zeros((len(names), vertex_count), dtype=np.float32)
    if vertex_count == 0 or not names:
        return weights
    copy = bmesh.new()
    try:
        copy.from_mesh(obj.data)
        layer = copy.verts.layers.deform.active
        if layer is None:  # no vertex was ever assigned to a group
            return weights
        # One dict-like {group index: weight} per vertex, in vertex order.
        deform_weights = list(map(operator.itemgetter(layer), copy.verts))
        for row, name in zip(weights, names, strict=True):
            weight_of = operator.methodcaller("get", obj.vertex_groups[name].index, 0.0)
            row[:] = np.fromiter(map(weight_of, deform_weights), np.float32, vertex_count)
    finally:
        copy.free()
    return weights


def set_vertex_group(obj, name, indices, weight=1.0):
    """Make vertex group `name` hold exactly `indices` at `weight`; return the group.

    Creates the group when absent. Object Mode only (Blender refuses vertex
    group edits in Edit Mode).
    """
    indices = np.asarray(indices, dtype=np.int64).ravel()
    group = obj.vertex_groups.get(name)
    if group is None:
        group = obj.vertex_groups.new(name=name)
    else:
        current = vertex_group_indices(obj, name)
        if len(current):
            group.remove(current.tolist())
    if len(indices):
        group.add(indices.tolist(), float(weight), "REPLACE")
    return group
