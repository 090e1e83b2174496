"""The scripting API, ``deform_object``, and the checks every Blender entry point shares.

    import laplace_addon
    from mathutils import Matrix
    info = laplace_addon.deform_object(
        bpy.data.objects["Bar"], anchors="fixed",
        handles={"tip": Matrix.Translation((0, 0, 1))}, method="arap")

Every failure raises ``DeformError`` (a ``ValueError``) with a message meant
for the user, before anything is written: the mesh stays as it was.
"""

import time

import numpy as np

from ..core import LaplacianDeformer
from ..core.affine import transformed
from . import mesh_io, preferences
from .guard import handlers_paused
from .session import (
    REST_ATTRIBUTE,
    ROLE_ANCHOR,
    constraints_from_roles,
    vertex_roles,
)

# Mesh ID property holding the topology signature the stored rest shape belongs to.
# The leading underscore hides it from the Custom Properties panel.
REST_TOPOLOGY_KEY = "_laplace_rest_topology"
# Mesh ID property holding the signature of the positions Laplace last wrote: any
# other change to them (Edit Mode, Apply Scale, Set Origin) would be lost by the
# next write from the stored rest shape.
WRITTEN_SHAPE_KEY = "_laplace_written_shape"


class DeformError(ValueError):
    """Bad input from the user or the scene; the message says what and how to fix it."""


def check_writable(obj):
    """Raise ``DeformError`` unless Laplace can safely write `obj`'s vertex positions."""
    if obj is None:
        raise DeformError("no object given: select a mesh object")
    if obj.type != "MESH":
        raise DeformError(f"'{obj.name}' is a {obj.type.lower()}, not a mesh")
    if obj.mode == "EDIT":
        raise DeformError(
            f"'{obj.name}' is in Edit Mode, where Blender discards written positions on "
            "leaving it: switch to Object Mode first"
        )
    if obj.data.shape_keys is not None:
        raise DeformError(
            f"'{obj.name}' has shape keys, which override the positions Laplace writes: "
            "apply or remove them first"
        )
    if len(obj.data.vertices) == 0:
        raise DeformError(f"'{obj.name}' has no vertices")


def rest_positions(obj):
    """The (n, 3) rest shape: the stored one if any, else the current positions.

    Raises ``DeformError`` when a stored rest shape belongs to another topology
    (vertices, edges or faces were edited since it was stored).
    """
    mesh = obj.data
    rest = mesh_io.read_point_vectors(mesh, REST_ATTRIBUTE)
    if rest is None:
        return mesh_io.read_positions(mesh)
    if mesh.get(REST_TOPOLOGY_KEY) != mesh_io.topology_signature(mesh):
        raise DeformError(
            f"the vertices or faces of '{obj.name}' changed since its rest shape was stored: "
            "Apply (keep the current shape as rest) or Unbind before deforming again"
        )
    check_unedited(obj)
    return rest


def check_unedited(obj):
    """Raise ``DeformError`` if `obj`'s positions are no longer those Laplace last wrote.

    A vertex moved in Edit Mode, Apply Scale or Set Origin changes them; a
    write from the stored rest shape would silently undo that edit.
    """
    mesh = obj.data
    written = mesh.get(WRITTEN_SHAPE_KEY)
    if written is not None and written != mesh_io.positions_signature(mesh_io.read_positions(mesh)):
        raise DeformError(
            f"the vertex positions of '{obj.name}' were changed outside Laplace since it last "
            "wrote them (Edit Mode, Apply Scale, Set Origin…): undo that, or Apply (keep the "
            "current shape as rest) or Unbind (keep the mesh as it is) before deforming again"
        )


def has_stored_rest(obj):
    """True when `obj`'s mesh carries a stored rest shape."""
    return mesh_io.read_point_vectors(obj.data, REST_ATTRIBUTE) is not None


def store_rest(obj, rest):
    """Keep `rest` as `obj`'s rest shape, with the topology it belongs to."""
    mesh = obj.data
    mesh_io.write_point_vectors(mesh, REST_ATTRIBUTE, rest)
    mesh[REST_TOPOLOGY_KEY] = mesh_io.topology_signature(mesh)


def drop_rest(obj):
    """Forget `obj`'s stored rest shape (its current shape becomes the rest)."""
    mesh = obj.data
    mesh_io.remove_attribute(mesh, REST_ATTRIBUTE)
    for key in (REST_TOPOLOGY_KEY, WRITTEN_SHAPE_KEY):
        if key in mesh:
            del mesh[key]


def _check_group(obj, name, role):
    if not name:
        raise DeformError(f"no {role} vertex group chosen for '{obj.name}'")
    if name not in obj.vertex_groups:
        raise DeformError(
            f"'{obj.name}' has no vertex group '{name}' ({role}): was it deleted or renamed?"
        )


def selection_roles(obj, anchor_group, handle_groups, roi_group=None):
    """Per-vertex roles (see ``session``) and the anchor/handle overlap count.

    Handle membership wins over anchors (Blender's Laplacian Deform modifier
    wants anchors to include the handles, so users coming from it do this).
    Two handles may not share vertices.
    """
    if not handle_groups:
        raise DeformError(f"'{obj.name}' has no handles: add one first")
    duplicates = {name for name in handle_groups if handle_groups.count(name) > 1}
    if duplicates:
        raise DeformError(f"vertex group(s) {sorted(duplicates)} used by more than one handle")
    groups = [(anchor_group, "anchor"), *((name, "handle") for name in handle_groups)]
    if roi_group:
        groups.append((roi_group, "region"))
    for name, role in groups:
        _check_group(obj, name, role)
    members = mesh_io.vertex_groups_indices(obj, [name for name, _ in groups])
    for (name, role), indices in zip(groups, members, strict=True):
        if len(indices) == 0:
            raise DeformError(f"the {role} vertex group '{name}' of '{obj.name}' is empty")
    anchors = members[0]
    handle_sets = members[1 : 1 + len(handle_groups)]
    roi = members[-1] if roi_group else None

    count = len(obj.data.vertices)
    membership = np.zeros(count, dtype=np.int64)
    for indices in handle_sets:
        membership[indices] += 1
    shared = np.flatnonzero(membership > 1)
    if len(shared):
        raise DeformError(
            f"handle vertex groups share {len(shared)} vertices (first: {int(shared[0])}): "
            "each vertex may follow one handle only"
        )
    roles, overlap = vertex_roles(count, anchors, handle_sets, roi)
    if not np.any(roles == ROLE_ANCHOR):
        raise DeformError(
            f"every vertex of the anchor group '{anchor_group}' is also in a handle group: "
            "nothing would stay fixed"
        )
    return roles, overlap


def as_matrix(value, what):
    """A (4, 4) float64 array from a ``mathutils.Matrix`` or nested sequences."""
    try:
        matrix = np.array([list(row) for row in value], dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise DeformError(f"{what} must be a 4×4 matrix, got {type(value).__name__}") from error
    if matrix.shape != (4, 4):
        raise DeformError(f"{what} must be a 4×4 matrix, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise DeformError(f"{what} contains NaN or infinite values")
    return matrix


def solver_options(
    method,
    weights,
    constraints,
    soft_weight,
    iterations,
    tolerance,
    keep_negative_weights,
    backend,
    lse_solver,
):
    """``LaplacianDeformer`` keyword arguments; a `backend` or `lse_solver` of None
    means the preferences'."""
    settings = preferences.current()
    return {
        "method": method,
        "weights": weights,
        "constraints": constraints,
        "soft_weight": soft_weight,
        "max_iterations": iterations,
        "tolerance": tolerance,
        "keep_negative_weights": keep_negative_weights,
        "backend": settings.backend if backend is None else backend,
        "lse_solver": settings.lse_solver if lse_solver is None else lse_solver,
    }


def check_finite(obj, positions):
    """Raise ``DeformError`` if a solve gave NaN or infinite positions."""
    if not np.all(np.isfinite(positions)):
        raise DeformError(f"the solve for '{obj.name}' gave non-finite positions; nothing written")


def write_deformed(obj, positions):
    """Write solved positions to `obj`, refusing non-finite ones."""
    check_finite(obj, positions)
    with handlers_paused():
        written = mesh_io.write_positions(obj.data, positions)
        obj.data[WRITTEN_SHAPE_KEY] = mesh_io.positions_signature(written)


def deform_object(
    obj,
    anchors="fixed",
    handles=None,
    method="arap",
    *,
    roi=None,
    weights="cotangent",
    constraints="hard",
    soft_weight=1.0,
    iterations=10,
    tolerance=1e-4,
    keep_negative_weights=False,
    backend=None,
    lse_solver=None,
):
    """Deform mesh object `obj` from its rest shape and write the result.

    Parameters
    ----------
    obj : bpy.types.Object, a mesh in Object Mode without shape keys
    anchors : str, vertex group that stays at rest
    handles : dict {vertex group name: 4×4 matrix}; each group's rest positions
        are transformed by its matrix (``mathutils.Matrix`` or nested sequences,
        acting on column vectors) in the object's local space
    method : "naive" | "lse" | "arap"
    roi : optional str, vertex group of the only vertices allowed to move
    weights : "cotangent" | "uniform"
    constraints : "hard" | "soft", with `soft_weight` the penalty weight
    iterations, tolerance : ARAP's iteration cap and relative energy tolerance
    keep_negative_weights : ARAP with cotangent weights: keep the negative
        weights of obtuse triangles as libigl does instead of raising them to zero
    backend : "auto" | "cholmod" | "superlu", or None for the add-on preferences
    lse_solver : "auto" | "direct" | "iterative" (``lse`` only), or None for the
        add-on preferences

    The first call stores the current shape as the rest shape (a hidden point
    attribute); later calls start from it, so the same arguments give the same
    mesh. ``bpy.ops.laplace.reset`` puts it back, ``laplace.apply`` keeps the
    current shape as the new rest.

    Returns
    -------
    dict: object, vertices, triangles, anchors, overlap (anchor vertices that a
    handle took over), handles {name: vertex count}, method, backend,
    lse_solver ("" unless ``lse``), bind_seconds, solve_seconds, iterations,
    max_residual, energy, and the engine's full ``stats``.

    Raises
    ------
    DeformError (a ValueError) on bad input; nothing is written then.
    """
    check_writable(obj)
    handles = dict(handles or {})
    names = list(handles)
    matrices = (
        np.stack([as_matrix(handles[name], f"handle '{name}'") for name in names])
        if names
        else None
    )
    rest = rest_positions(obj)
    roles, overlap = selection_roles(obj, anchors, names, roi)
    layout = constraints_from_roles(roles)
    triangles = mesh_io.loop_triangles(obj.data)
    if len(triangles) == 0:
        raise DeformError(f"'{obj.name}' has no faces to deform")
    options = solver_options(
        method,
        weights,
        constraints,
        soft_weight,
        iterations,
        tolerance,
        keep_negative_weights,
        backend,
        lse_solver,
    )
    start = time.perf_counter()
    try:
        deformer = LaplacianDeformer(
            rest, triangles, layout.anchors, layout.handles, roi=layout.roi, **options
        )
        targets = transformed(
            rest[layout.handles], layout.handle_ids, np.asarray(matrices, dtype=np.float64)
        )
        positions = deformer.deform(targets, warm_start=False)
    except ValueError as error:
        raise DeformError(f"cannot deform '{obj.name}': {error}") from error
    total_seconds = time.perf_counter() - start
    check_finite(obj, positions)  # before storing anything
    if not has_stored_rest(obj):
        store_rest(obj, rest)
    write_deformed(obj, positions)
    stats = deformer.stats
    return {
        "object": obj.name,
        "vertices": stats.vertices,
        "triangles": stats.triangles,
        "anchors": len(layout.anchors),
        "overlap": overlap,
        "handles": {
            name: int(np.count_nonzero(layout.handle_ids == number))
            for number, name in enumerate(names)
        },
        "method": stats.method,
        "backend": stats.backend,
        "lse_solver": stats.lse_solver,
        "bind_seconds": stats.bind_seconds,
        "solve_seconds": stats.solve_seconds,
        "total_seconds": total_seconds,
        "iterations": stats.iterations,
        "max_residual": stats.max_residual,
        "energy": stats.energy,
        "stats": stats.as_dict(),
    }
