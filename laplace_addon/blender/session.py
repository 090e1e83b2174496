"""What cannot live in a ``.blend``: factored deformers, for this Blender session.

A ``Binding`` is kept per mesh object, keyed by the object's ``session_uid``
(Python references to objects die on undo and file load; the uid does not, and
it survives renames, so a binding follows its object and never passes to
another object given its old name). The handlers drop every binding on load,
undo and redo; the next live update rebuilds it from what the file holds
(``stored``): the rest shape and per-vertex roles, the settings on the object.
Imports no ``bpy``.
"""

import dataclasses

import numpy as np

from ..core import LaplacianDeformer
from ..core.distortion import Distortion
from ..core.options import DeformOptions
from ..core.symmetry import Mirror, mirrored_transforms, symmetrized_keeping
from .roles import Constraints, constraints_from_roles, mirrored_constraints


@dataclasses.dataclass
class Binding:
    """A factored deformer for one mesh object and the role layout it was built for."""

    deformer: LaplacianDeformer
    constraints: Constraints
    topology: str
    handle_count: int
    options: DeformOptions  # the options it was built with
    mirror: Mirror | None = None  # the symmetry it mirrors handle motions by, if any
    symmetry: tuple | None = None  # the (axis name, tolerance) the mirror was found with
    mesh_uid: int = 0  # session_uid of the mesh it was built from (``store`` records it)
    # Whether the shape shown came from a warm start: converged, but from where the
    # previous solve left off, so a frame change solves it again cold.
    shown_warm: bool = False
    # (n,) bool, the vertices a symmetrizing projection leaves alone (``kept_vertices``):
    # fixed by the constraints, so found once at bind, not at every update.
    kept: np.ndarray | None = None
    # The distortion measures asked for, by kind, built on first use (``distortion``).
    distortions: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def build(
        cls, rest, triangles, roles, topology, handle_count, options, mirror=None, symmetry=None
    ):
        """Bind: factor the system for `roles` with ``DeformOptions`` `options`.

        rest : (n, 3) float64, triangles : (m, 3) int, roles : (n,) int (``roles``).
        With a `mirror`, each handle's mirrored vertices are handles too
        (``roles.mirrored_constraints``); `symmetry` records what found it.
        """
        constraints = constraints_from_roles(roles)
        if mirror is not None:
            constraints = mirrored_constraints(constraints, mirror, handle_count)
        deformer = LaplacianDeformer(
            rest,
            triangles,
            constraints.anchors,
            constraints.handles,
            roi=constraints.roi,
            # Handles follow Empties, one affine map each: precompute the responses.
            affine_groups=constraints.handle_ids,
            **options.as_dict(),
        )
        kept = None if mirror is None else kept_vertices(constraints, len(deformer.rest))
        return cls(
            deformer, constraints, topology, handle_count, options, mirror, symmetry, kept=kept
        )

    def fits(self, options):
        """Whether `options` build the same deformer as this binding's (``relevant``)."""
        return self.options.relevant() == options.relevant()

    def solve(self, matrices, warm_start=True, interactive=False):
        """(n, 3) positions with handle k moved by ``matrices[k]`` (its mirror image by S M S).

        `interactive`: the engine's fast shape for a drag instead of the converged one.
        """
        if self.mirror is not None:
            mirrored = np.concatenate([matrices, mirrored_transforms(self.mirror, matrices)])
            # A last handle whose mirror image it holds itself adds no group.
            matrices = mirrored[: self.deformer.affine_group_count]
        positions = self.deformer.deform_affine(
            matrices, warm_start=warm_start, interactive=interactive
        )
        return self.symmetrized(positions)

    def distortion(self, kind):
        """The ``core.distortion.Distortion`` of `kind` against this binding's rest shape."""
        if kind not in self.distortions:
            deformer = self.deformer
            self.distortions[kind] = Distortion(deformer.rest, deformer.triangles, kind)
        return self.distortions[kind]

    def symmetrized(self, positions):
        """The deformer's (n, 3) `positions` projected onto the mirror symmetry, if any."""
        if self.mirror is None:
            return positions
        return symmetrized_keeping(self.mirror, positions, self.kept)


def kept_vertices(constraints, count):
    """(count,) bool: the vertices a solve keeps where its constraints put them.

    Anchors, handles, and the vertices outside the region of interest.
    """
    kept = np.zeros(count, dtype=bool)
    if constraints.roi is not None:
        kept[:] = True
        kept[constraints.roi] = False
    kept[constraints.anchors] = True
    kept[constraints.handles] = True
    return kept


_bindings = {}

# Topology signatures by mesh (``session_uid``: names repeat across linked
# libraries), trusted until the depsgraph reports a geometry update of that
# mesh (a rename is one): hashing every face corner costs about 10 ms at
# 100k vertices, which would otherwise be paid on every live update. Positions
# written from inside the depsgraph handler (a live solve) are reported by no
# later update, so a drag hashes once; any other geometry change, ours from an
# operator or anyone else's, makes the next update hash again.
_trusted_topology = {}  # mesh session_uid → (element counts, signature)


def trusted_topology(mesh, counts):
    """The signature last verified for `mesh` if no geometry update came since."""
    entry = _trusted_topology.get(mesh.session_uid)
    return entry[1] if entry is not None and entry[0] == counts else None


def trust_topology(mesh, counts, signature):
    _trusted_topology[mesh.session_uid] = (counts, signature)


def geometry_updated(mesh_uids):
    """Meshes (``session_uid``) whose geometry the depsgraph re-evaluated: their
    topology is checked again."""
    for uid in mesh_uids:
        _trusted_topology.pop(uid, None)


def _key(obj):
    return obj.session_uid


def lookup(obj, topology):
    """The binding of `obj` if one exists for exactly this topology."""
    binding = _bindings.get(_key(obj))
    return binding if binding is not None and binding.topology == topology else None


def lookup_any(obj):
    """The binding of `obj` whatever its topology, or None."""
    return _bindings.get(_key(obj))


def store(obj, binding):
    """Keep `binding` as the only one for `obj`, built from `obj`'s current mesh."""
    binding.mesh_uid = obj.data.session_uid
    _bindings[_key(obj)] = binding


def forget(obj):
    """Drop `obj`'s binding."""
    _bindings.pop(_key(obj), None)


def keep_only(uids):
    """Drop the bindings of objects whose ``session_uid`` is not in `uids` (deleted ones)."""
    for key in [key for key in _bindings if key not in uids]:
        del _bindings[key]


def clear():
    """Drop all bindings and trusted topologies (file load, undo, redo, unregister)."""
    _bindings.clear()
    _trusted_topology.clear()
