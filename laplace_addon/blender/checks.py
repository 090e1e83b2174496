"""The checks every Blender entry point makes before it writes: the object, its groups, matrices.

Each raises ``DeformError`` with a message for the user; nothing has been written then.
"""

import bpy
import numpy as np

from ..core import validation
from . import mesh_io, shape_keys
from .errors import DeformError
from .roles import ROLE_ANCHOR, vertex_roles


def check_writable(obj):
    """Raise ``DeformError`` unless Laplace can safely write `obj`'s vertex positions."""
    if obj is None:
        raise DeformError("no object given: select a mesh object")
    if obj.type != "MESH":
        raise DeformError(f"'{obj.name}' is {mesh_io.object_kind(obj)}, not a mesh")
    if obj.mode == "EDIT":
        raise DeformError(
            f"'{obj.name}' is in Edit Mode, where Blender discards written positions on "
            "leaving it: switch to Object Mode first"
        )
    try:
        shape_keys.check_reference(obj)
    except ValueError as error:
        raise DeformError(str(error)) from None
    if len(obj.data.vertices) == 0:
        raise DeformError(f"'{obj.name}' has no vertices")
    check_local(obj)


def check_local(obj):
    """Raise ``DeformError`` if `obj` or its mesh is linked from a library (or an override of one).

    Their data is read-only (a library override does not override vertex
    positions): Laplace's writes would not show, or be lost on reopening.
    """
    mesh = obj.data
    for data, what in ((mesh, f"the mesh '{mesh.name}' of '{obj.name}'"), (obj, f"'{obj.name}'")):
        library = data.library
        if library is None and data.override_library is not None:
            library = data.override_library.reference.library
        if library is not None or data.override_library is not None:
            source = f" '{library.filepath}'" if library is not None else ""
            raise DeformError(
                f"{what} is linked from the library{source}, which Laplace cannot write: "
                "make it local first (Object ▸ Relations ▸ Make Local ▸ Selected Objects and Data)"
            )


def mesh_users(obj):
    """The objects that use `obj`'s mesh (linked duplicates, Alt-D), `obj` first.

    Loops over the file's objects: for operators and messages, never per update.
    """
    return [obj, *(other for other in bpy.data.objects if other.data == obj.data and other != obj)]


def check_single_user(obj):
    """Raise ``DeformError`` if `obj`'s mesh is shared with other objects (linked duplicates).

    The copies would pull the one mesh each toward their own Empties, and one
    rest shape cannot serve several bindings. Cheap: Blender counts the users.
    """
    mesh = obj.data
    if mesh.users - int(mesh.use_fake_user) <= 1:
        return
    others = [other.name for other in mesh_users(obj)[1:]]
    if others:
        raise DeformError(
            f"the mesh '{mesh.name}' of '{obj.name}' is also used by "
            f"{', '.join(repr(name) for name in others)} (linked duplicates): make it "
            "single-user first (Object ▸ Relations ▸ Make Single User ▸ Object & Data)"
        )


def _check_group(obj, name, role):
    if not name:
        raise DeformError(f"no {role} vertex group chosen for '{obj.name}'")
    if name not in obj.vertex_groups:
        raise DeformError(
            f"'{obj.name}' has no vertex group '{name}' ({role}): was it deleted or renamed?"
        )


def selection_roles(obj, anchor_group, handle_groups, roi_group=None):
    """(n,) int64 per-vertex roles (see ``roles``) and the anchor/handle overlap count.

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
            # A member at weight 0 is no member (see the README): "empty" would be untrue.
            raise DeformError(
                f"the {role} vertex group '{name}' of '{obj.name}' has no vertex with a weight "
                "above 0"
            )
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


def triangles_of(obj):
    """(m, 3) int triangles of `obj`'s mesh; ``DeformError`` when it has no faces."""
    triangles = mesh_io.loop_triangles(obj.data)
    if len(triangles) == 0:
        raise DeformError(f"'{obj.name}' has no faces to deform")
    return triangles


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
    try:
        validation.as_transforms(matrix[None], 1)
    except ValueError as error:
        raise DeformError(f"{what}: {error}".replace("transform 0 ", "the matrix ")) from None
    return matrix
