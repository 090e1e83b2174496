"""Handle poses: where each handle's Empty stands, and the motion it asks of its vertices.

Handle transforms are taken in the mesh object's local space: with W the mesh
object's world matrix, E_k the Empty's and B_k the Empty's local matrix at
bind (``W⁻¹ E_k`` then), handle k's vertices move by

    D_k = (W⁻¹ E_k) B_k⁻¹

applied to their rest positions. Moving the mesh object together with its
Empties therefore deforms nothing; moving an Empty alone pulls its handle.
The poses are stored on the handles (``stored``), as (4, 4) float64 matrices here.
"""

import bpy
import numpy as np

from ..core.rigid_fit import rigid_fit
from . import mesh_io, stored
from .errors import DeformError
from .guard import handlers_paused

# Two handle matrices closer than this count as equal, relative to their linear
# parts' size and, for translations, to the mesh's: an Empty's matrix comes back
# about 1e-7 off (float32) after an update that did not move it.
MATRIX_TOLERANCE = 1e-5


def matrices_close(a, b, size=1.0):
    """Whether (4, 4) poses `a` and `b` are the same up to rounding.

    The linear parts are compared relative to their largest entry (at least 1),
    the translations relative to `size`, the mesh's extent in local units
    (``mesh_size``), so that a small mesh's small moves still count.
    """
    linear = max(1.0, float(np.abs(a[:3, :3]).max()), float(np.abs(b[:3, :3]).max()))
    reach = max(size, float(np.abs(a[:3, 3]).max()), float(np.abs(b[:3, 3]).max()))
    return (
        float(np.abs(a[:3, :3] - b[:3, :3]).max()) <= MATRIX_TOLERANCE * linear
        and float(np.abs(a[:3, 3] - b[:3, 3]).max()) <= MATRIX_TOLERANCE * reach
        and float(np.abs(a[3] - b[3]).max()) <= MATRIX_TOLERANCE
    )


def mesh_size(obj):
    """The largest extent of `obj`'s bounding box in its local space (1 for a single point)."""
    extent = float(np.ptp(np.array(obj.bound_box), axis=0).max())
    return extent if extent > 0 else 1.0


def inverse(matrix, what):
    """``matrix⁻¹``, or ``DeformError`` naming `what` when it is singular (a zero scale)."""
    try:
        return np.linalg.inv(matrix)
    except np.linalg.LinAlgError:
        raise DeformError(f"the transform of {what} is not invertible (a scale of 0?)") from None


def local_matrix(obj, empty, depsgraph=None):
    """The Empty's world matrix in the mesh object's local space, ``W⁻¹ E``."""
    if depsgraph is not None:
        obj, empty = obj.evaluated_get(depsgraph), empty.evaluated_get(depsgraph)
    return inverse(np.array(obj.matrix_world), f"'{obj.name}'") @ np.array(empty.matrix_world)


def record_reference(obj, handle):
    """Take the handle's Empty pose now as the one that stands for the rest shape."""
    stored.set_reference(handle, local_matrix(obj, handle.empty))


def check_handles(obj):
    """Raise ``DeformError`` unless every handle has an Empty and an existing vertex group."""
    settings = obj.laplace_deform
    if len(settings.handles) == 0:
        raise DeformError(f"'{obj.name}' has no handles: add one first")
    for number, handle in enumerate(settings.handles, start=1):
        label = f"handle {number} ('{handle.vertex_group}')"
        if handle.empty is not None and not handle.empty.users_scene:
            _let_go_of_deleted(handle)
        if handle.empty is None:
            raise DeformError(f"{label} of '{obj.name}' has no Empty: was it deleted?")
        if _follows_geometry_of(handle.empty, obj):
            raise DeformError(
                f"the Empty '{handle.empty.name}' of {label} of '{obj.name}' follows the "
                f"vertices of '{obj.name}' (a vertex parent, or a constraint targeting its "
                "vertex group or surface), so every solve would move it again: make it follow "
                "another object"
            )
        if handle.vertex_group not in obj.vertex_groups:
            raise DeformError(
                f"{label} of '{obj.name}': the vertex group no longer exists (deleted or renamed?)"
            )


def is_evaluated(obj, depsgraph):
    """Whether the depsgraph evaluates `obj`'s transform: enabled in the view layer's viewports.

    The handles' pointers pull a disabled Empty into the depsgraph as a bare ID,
    "evaluated" without its transform, so ``is_evaluated`` alone cannot tell.
    Hidden with the eye still counts: Blender evaluates those.
    """
    return (
        obj.evaluated_get(depsgraph).is_evaluated
        and not obj.hide_viewport
        and depsgraph.view_layer.objects.get(obj.name) is not None
        and _in_a_shown_collection(obj, depsgraph.scene)
    )


def _in_a_shown_collection(obj, scene):
    """Whether a chain of collections, none disabled in viewports, links `obj` to `scene`.

    Disabling a collection disables everything nested in it, so the chain is
    followed down from the scene's collection (scenes hold few collections).
    """
    own = {collection.session_uid for collection in obj.users_collection}
    pending = [scene.collection]
    while pending:
        collection = pending.pop()
        if collection.session_uid in own:
            return True
        pending.extend(child for child in collection.children if not child.hide_viewport)
    return False


def _let_go_of_deleted(handle):
    """Clear the handle's pointers to an Empty deleted from every scene.

    Deleting an object with X only unlinks it while a pointer property holds
    it: without this, the deleted Empty would be kept alive and saved.
    """
    deleted = handle.empty
    with handlers_paused():
        handle.empty = None
        if handle.bound_empty == deleted:
            handle.bound_empty = None


# Parent types and constraints through which an object follows a mesh's vertices.
_VERTEX_PARENTS = {"VERTEX", "VERTEX_3"}
_SURFACE_CONSTRAINTS = {"SHRINKWRAP"}


def _follows_geometry_of(empty, obj):
    """Whether `empty`'s transform depends on `obj`'s vertices, through parents and constraints.

    Walks the parent chain and the constraint targets (and theirs); a vertex
    parent on `obj`, or a constraint on `obj` with a vertex group (``subtarget``)
    or one that reads its surface, is such a dependency. Following `obj`'s
    transform only is not: handle motions are taken relative to it.
    """
    seen, pending = set(), [empty]
    while pending:
        current = pending.pop()
        if current.session_uid in seen:
            continue
        seen.add(current.session_uid)
        if current.parent is not None:
            if current.parent == obj and current.parent_type in _VERTEX_PARENTS:
                return True
            pending.append(current.parent)
        for constraint in current.constraints:
            target = getattr(constraint, "target", None)
            if target is None:
                continue
            if target == obj and (
                getattr(constraint, "subtarget", "") or constraint.type in _SURFACE_CONSTRAINTS
            ):
                return True
            pending.append(target)
    return False


def check_evaluated(obj, depsgraph=None):
    """Raise ``DeformError`` unless `obj` and its handles' Empties are evaluated in the view layer.

    An object disabled in viewports, in an excluded collection or only in
    another scene is not evaluated: its ``matrix_world`` is whatever was last
    flushed to it (the identity after reopening a file), so a pose read from it
    would send the handle to the mesh's origin, or, for the mesh, measure the
    Empties from a stale place.
    """
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    shown = "(disabled in viewports, in an excluded collection or in another scene): show it"
    if not is_evaluated(obj, depsgraph):
        raise DeformError(f"'{obj.name}' is hidden or excluded {shown}")
    for number, handle in enumerate(obj.laplace_deform.handles, start=1):
        empty = handle.empty
        if empty is not None and not is_evaluated(empty, depsgraph):
            raise DeformError(
                f"the Empty '{empty.name}' of handle {number} ('{handle.vertex_group}') of "
                f"'{obj.name}' is hidden or excluded {shown}"
            )


def check_bound_handles(obj):
    """Raise ``DeformError`` unless each handle still has the vertex group and Empty of its bind.

    The stored roles number the handles in their list order at bind: a handle
    removed, added or pointed at another group would otherwise move the
    vertices of the handle that held its place. A handle given another Empty
    would measure that Empty's pose against the reference pose of the first.
    """
    for number, handle in enumerate(obj.laplace_deform.handles, start=1):
        if handle.vertex_group != handle.bound_group:
            was = f"'{handle.bound_group}'" if handle.bound_group else "no handle"
            raise DeformError(
                f"handle {number} of '{obj.name}' is '{handle.vertex_group}' but was {was} "
                "at bind: Bind again"
            )
        if not stored.same_empty_as_bound(handle):
            was = (
                f"'{handle.bound_empty.name}'" if handle.bound_empty else "an object since deleted"
            )
            raise DeformError(
                f"handle {number} of '{obj.name}' follows '{handle.empty.name}' but followed "
                f"{was} at bind: Bind again"
            )


def kept_reference(settings, handle):
    """The (4, 4) reference pose a Bind keeps for `handle`, or None when it needs a new one.

    Binding again an object that is bound (to add a handle, or after changing a
    group) keeps the reference poses of the handles that are unchanged since,
    so that their Empties' current poses still mean what they meant and the
    shape does not jump back to rest.
    """
    unchanged = (
        settings.is_bound
        and handle.vertex_group == handle.bound_group
        and stored.same_empty_as_bound(handle)
        and stored.is_recorded(handle.bind_matrix)
    )
    return stored.pose(handle.bind_matrix) if unchanged else None


def reference_holding_shown(obj, handle, current, rest, shown):
    """The (4, 4) reference pose that holds the handle's vertices where the mesh shows them.

    With F the rigid motion that best maps the vertices' rest positions onto
    their shown ones, fitted in world space, the reference W⁻¹ F⁻¹ W · current
    (W the mesh object's world matrix) makes the handle's motion W⁻¹ F W at the
    Empty's current pose. In world space the reference is F⁻¹ times the Empty's
    world matrix, a pose an Empty can take even when the mesh object is scaled
    unevenly (where a local-space fit would ask Reset for a sheared Empty).
    """
    world = np.array(obj.matrix_world)
    vertices = mesh_io.vertex_group_indices(obj, handle.vertex_group)

    def in_world(points):
        return points[vertices] @ world[:3, :3].T + world[:3, 3]

    shown_by = rigid_fit(in_world(rest), in_world(shown))
    return np.linalg.inv(world) @ np.linalg.inv(shown_by) @ world @ current


def handle_deltas(obj, depsgraph=None):
    """(k, 4, 4) local-space motions D_k of the handles since bind, and the (k, 4, 4) poses."""
    settings = obj.laplace_deform
    locals_, deltas = [], []
    for handle in settings.handles:
        if not stored.is_recorded(handle.bind_matrix):
            raise DeformError(
                f"handle '{handle.vertex_group}' of '{obj.name}' has no reference pose yet: "
                "Bind (or Apply) records where its Empty stands for the rest shape"
            )
        current = local_matrix(obj, handle.empty, depsgraph)
        locals_.append(current)
        reference = inverse(stored.pose(handle.bind_matrix), f"'{handle.empty.name}' at bind")
        deltas.append(current @ reference)
    return np.stack(deltas), np.stack(locals_)
