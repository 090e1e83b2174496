"""What cannot live in a ``.blend``: factored deformers, for this Blender session.

A ``Binding`` is kept per mesh object, keyed by the object's name and its
topology signature (Python references to objects die on undo and file load;
names and topology do not). The handlers drop every binding on load, undo and
redo; the next live update rebuilds it from what the file holds: the rest
shape and per-vertex roles in point attributes, the settings on the object.

Per-vertex roles (the ``.laplace_role`` INT point attribute):

    ROLE_OUTSIDE (-1)      outside the region of interest, never moves
    ROLE_FREE (0)          solved for
    ROLE_ANCHOR (1)        stays at rest
    ROLE_FIRST_HANDLE + k  follows handle k (0-based, in the settings' order)
"""

import dataclasses

import bpy
import numpy as np

from ..core import LaplacianDeformer

ROLE_OUTSIDE = -1
ROLE_FREE = 0
ROLE_ANCHOR = 1
ROLE_FIRST_HANDLE = 2

REST_ATTRIBUTE = ".laplace_rest"
ROLE_ATTRIBUTE = ".laplace_role"


def vertex_roles(count, anchors, handle_sets, roi=None):
    """Per-vertex roles from index sets; handle membership wins over anchors.

    Parameters
    ----------
    count : int, number of vertices
    anchors : int indices of the anchor group
    handle_sets : list of int index arrays, one per handle (pairwise disjoint)
    roi : optional int indices of the region of interest

    Returns
    -------
    roles : (count,) int64, see the module docstring
    overlap : int, anchor vertices that are also handle vertices
    """
    roles = np.full(count, ROLE_FREE, dtype=np.int64)
    if roi is not None:
        roles[:] = ROLE_OUTSIDE
        roles[roi] = ROLE_FREE
    roles[anchors] = ROLE_ANCHOR
    in_handle = np.zeros(count, dtype=bool)
    for number, members in enumerate(handle_sets):
        roles[members] = ROLE_FIRST_HANDLE + number
        in_handle[members] = True
    overlap = int(np.count_nonzero(in_handle[np.asarray(anchors, dtype=np.int64)]))
    return roles, overlap


@dataclasses.dataclass
class Constraints:
    """The engine's view of a role array."""

    anchors: np.ndarray  # int64 indices
    handles: np.ndarray  # int64 indices, grouped by handle
    handle_ids: np.ndarray  # for each entry of `handles`, the handle it belongs to
    roi: np.ndarray | None  # int64 indices, or None for the whole mesh


def constraints_from_roles(roles):
    """Split a role array into anchors, handles (grouped, in handle order) and ROI."""
    handle_vertices = np.flatnonzero(roles >= ROLE_FIRST_HANDLE)
    # A stable sort by handle number keeps each handle's vertices in index order.
    order = np.argsort(roles[handle_vertices], kind="stable")
    handles = handle_vertices[order]
    roi = np.flatnonzero(roles != ROLE_OUTSIDE) if np.any(roles == ROLE_OUTSIDE) else None
    return Constraints(
        anchors=np.flatnonzero(roles == ROLE_ANCHOR),
        handles=handles,
        handle_ids=roles[handles] - ROLE_FIRST_HANDLE,
        roi=roi,
    )


@dataclasses.dataclass
class Binding:
    """A factored deformer for one mesh object and the role layout it was built for."""

    deformer: LaplacianDeformer
    constraints: Constraints
    topology: str
    handle_count: int
    options: dict  # the LaplacianDeformer keyword arguments it was built with

    @classmethod
    def build(cls, rest, triangles, roles, topology, handle_count, **options):
        """Bind: factor the system for `roles` (``LaplacianDeformer`` keyword `options`)."""
        constraints = constraints_from_roles(roles)
        deformer = LaplacianDeformer(
            rest,
            triangles,
            constraints.anchors,
            constraints.handles,
            roi=constraints.roi,
            # Handles follow Empties, one affine map each: precompute the responses.
            affine_groups=constraints.handle_ids,
            **options,
        )
        return cls(deformer, constraints, topology, handle_count, options)

    def solve(self, matrices, warm_start=True):
        """(n, 3) positions with handle k moved by ``matrices[k]`` from rest."""
        return self.deformer.deform_affine(matrices, warm_start=warm_start)


_bindings = {}

# Topology signatures by mesh name, trusted until the depsgraph reports a
# geometry update of that mesh: hashing every face corner costs about 10 ms at
# 100k vertices, which would otherwise be paid on every live update. Positions
# written from inside the depsgraph handler (a live solve) are reported by no
# later update, so a drag hashes once; any other geometry change, ours from an
# operator or anyone else's, makes the next update hash again.
_trusted_topology = {}  # mesh name → (element counts, signature)


def trusted_topology(mesh_name, counts):
    """The signature last verified for `mesh_name` if no geometry update came since."""
    entry = _trusted_topology.get(mesh_name)
    return entry[1] if entry is not None and entry[0] == counts else None


def trust_topology(mesh_name, counts, signature):
    _trusted_topology[mesh_name] = (counts, signature)


def geometry_updated(mesh_names):
    """Meshes whose geometry the depsgraph re-evaluated: their topology is checked again."""
    for name in mesh_names:
        _trusted_topology.pop(name, None)


def _key(obj):
    # session_uid survives renames, so a binding follows its object and never
    # passes to another object given its old name.
    return obj.session_uid


def lookup(obj, topology):
    """The binding of `obj` if one exists for exactly this topology."""
    binding = _bindings.get(_key(obj))
    return binding if binding is not None and binding.topology == topology else None


def lookup_any(obj):
    """The binding of `obj` whatever its topology, or None."""
    return _bindings.get(_key(obj))


def store(obj, binding):
    """Keep `binding` as the only one for `obj`."""
    _bindings[_key(obj)] = binding


def forget(obj):
    """Drop `obj`'s binding."""
    _bindings.pop(_key(obj), None)


def clear():
    """Drop all bindings and trusted topologies (file load, undo, redo, unregister)."""
    _bindings.clear()
    _trusted_topology.clear()


def bound_names():
    """Names of the objects that have a binding in this session."""
    return {obj.name for obj in bpy.data.objects if _key(obj) in _bindings}
