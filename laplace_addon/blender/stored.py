"""Everything the Blender layer keeps in a ``.blend``, and ``read``, the one check of it.

On the mesh (``obj.data``), written by Bind, Deform and every live solve:

    .laplace_rest            FLOAT_VECTOR point attribute, (n, 3): the rest shape
    .laplace_role            INT point attribute, (n,): each vertex's role (``roles``)
    _laplace_rest_topology   ID property, str: ``mesh_io.topology_signature`` of the
                             mesh the rest shape belongs to
    _laplace_written_shape   ID property, str: ``mesh_io.positions_signature`` of the
                             positions Laplace last wrote; any other change to them
                             (Edit Mode, Apply Scale, Set Origin) would be lost by the
                             next write from the rest shape; for a mesh with shape keys,
                             of the "Laplace" shape key Laplace writes instead
    _laplace_made_shape_keys ID property, bool: Laplace made the mesh's shape keys
                             (``shape_keys``), so Unbind and Apply remove them again

On the object, in ``obj.laplace_deform`` (``properties``): ``is_bound``, and for each
handle ``bind_matrix`` (the Empty's pose that stands for the rest shape) and
``solved_matrix`` (its pose at the latest solve), both 16 floats in row-major order
in the mesh object's local space, all zeros meaning "not recorded"; ``bound_group``,
``bound_empty`` and ``bound_empty_recorded`` (what the handle was at bind).

A leading dot hides an attribute from the attribute lists, a leading underscore an ID
property from the Custom Properties panel. These names are the file format: files
saved by earlier versions are read with them (``tests/blender/test_blender_saved_files``).
What cannot live in a file, the factored systems, is in ``session``.
"""

import dataclasses

import numpy as np

from ..core.validation import in_single_precision
from . import mesh_io, shape_keys
from .errors import DeformError
from .guard import handlers_paused
from .roles import handle_count

REST_ATTRIBUTE = ".laplace_rest"
ROLE_ATTRIBUTE = ".laplace_role"
REST_TOPOLOGY_KEY = "_laplace_rest_topology"
WRITTEN_SHAPE_KEY = "_laplace_written_shape"


@dataclasses.dataclass(frozen=True)
class StoredBinding:
    """What a bound mesh holds, verified against the mesh as it is now."""

    rest: np.ndarray  # (n, 3) float64 rest positions
    roles: np.ndarray  # (n,) int64 role codes, see ``roles``
    topology: str  # the signature the rest shape belongs to (the mesh's current one)
    handle_count: int  # handles the roles number


def read(obj):
    """The binding `obj`'s mesh stores, verified once, as a ``StoredBinding``.

    Raises ``DeformError`` when the rest shape or roles are missing, when the
    vertices or faces changed since they were stored, or when the positions are
    no longer those Laplace last wrote.
    """
    roles = mesh_io.read_point_ints(obj.data, ROLE_ATTRIBUTE)
    if roles is None or not has_rest(obj):
        raise DeformError(
            f"the mesh '{obj.data.name}' of '{obj.name}' holds no stored binding (another mesh "
            "swapped in, or its data removed): Bind again"
        )
    rest = rest_positions(obj)
    return StoredBinding(rest, roles, obj.data[REST_TOPOLOGY_KEY], handle_count(roles))


def has_rest(obj):
    """True when `obj`'s mesh carries a stored rest shape."""
    return mesh_io.read_point_vectors(obj.data, REST_ATTRIBUTE) is not None


def rest_topology(obj):
    """The topology signature the stored rest shape belongs to, or None."""
    return obj.data.get(REST_TOPOLOGY_KEY)


def rest_positions(obj):
    """The (n, 3) float64 rest shape: the stored one if any, else the current positions.

    Raises ``DeformError`` when a stored rest shape belongs to another topology
    (vertices, edges or faces were edited since it was stored) or the positions
    were changed outside Laplace (``check_unedited``).
    """
    mesh = obj.data
    rest = mesh_io.read_point_vectors(mesh, REST_ATTRIBUTE)
    if rest is None:
        return shape_keys.reference_positions(obj)
    if REST_TOPOLOGY_KEY not in mesh:
        # The attribute without the record of its mesh: Join (Ctrl-J) merges a
        # bound mesh's attributes into one that never stored a rest shape.
        raise DeformError(
            f"'{obj.name}' carries a Laplace rest shape it never stored (joined from a bound "
            "mesh?): Unbind clears it, then Bind"
        )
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
    shown = shape_keys.shown_positions(obj) if written is not None else None
    if written is not None and written != mesh_io.positions_signature(shown):
        raise DeformError(
            f"the vertex positions of '{obj.name}' were changed outside Laplace since it last "
            "wrote them (Edit Mode, Apply Scale, Set Origin…): undo that, or Apply (keep the "
            "current shape as rest) or Unbind (keep the mesh as it is) before deforming again"
        )


def store_rest(obj, rest):
    """Keep (n, 3) `rest` as `obj`'s rest shape, with the topology it belongs to."""
    mesh = obj.data
    mesh_io.write_point_vectors(mesh, REST_ATTRIBUTE, rest)
    mesh[REST_TOPOLOGY_KEY] = mesh_io.topology_signature(mesh)


def store_roles(obj, roles):
    """Keep the (n,) role codes of `obj`'s vertices."""
    mesh_io.write_point_ints(obj.data, ROLE_ATTRIBUTE, roles)


def as_stored(obj, positions):
    """`positions` (n, 3) in single precision, as Blender stores them: (n, 3) float32.

    Raises ``DeformError`` if a solve gave NaN or infinite positions, or ones
    beyond single precision's range (3.4e38), which would be stored as infinite.
    """
    single = in_single_precision(positions)
    if single is None:
        raise DeformError(
            f"the solve for '{obj.name}' gave non-finite positions (or ones beyond single "
            "precision, Blender's); nothing written"
        )
    return single


def write_shape(obj, positions):
    """Write (n, 3) solved positions to `obj` and sign them; non-finite ones are refused.

    They go into the vertex positions, or the "Laplace" shape key (``shape_keys``).
    """
    positions = as_stored(obj, positions)
    with handlers_paused():
        # A Basis made now is made from the rest shape, not from a shape shown; only
        # the first write into a shape key makes one, so only it reads the rest.
        rest = None
        if shape_keys.makes_basis(obj):
            rest = mesh_io.read_point_vectors(obj.data, REST_ATTRIBUTE)
        written = shape_keys.write(obj, positions, rest)
        obj.data[WRITTEN_SHAPE_KEY] = mesh_io.positions_signature(written)


def drop(obj):
    """Forget the rest shape, roles and signatures of `obj`'s mesh (the settings stay)."""
    mesh = obj.data
    mesh_io.remove_attribute(mesh, REST_ATTRIBUTE)
    mesh_io.remove_attribute(mesh, ROLE_ATTRIBUTE)
    for key in (REST_TOPOLOGY_KEY, WRITTEN_SHAPE_KEY):
        if key in mesh:
            del mesh[key]


# The handles' stored poses ---------------------------------------------------


def pose(values):
    """A (4, 4) float64 matrix from a handle's 16 stored row-major floats."""
    return np.asarray(values, dtype=np.float64).reshape(4, 4)


def is_recorded(values):
    """False for the all-zero default of a stored pose."""
    return bool(np.any(np.asarray(values, dtype=np.float64)))


def set_reference(handle, local_pose):
    """Keep (4, 4) `local_pose` as the handle's pose for the rest shape, and as solved."""
    values = np.asarray(local_pose, dtype=np.float64).ravel()
    handle.bind_matrix = values
    handle.solved_matrix = values


def set_solved(handle, local_pose):
    """Record (4, 4) `local_pose` as the one the mesh was last solved for."""
    handle.solved_matrix = np.asarray(local_pose, dtype=np.float64).ravel()


def record_bound(handle):
    """Record the handle's vertex group and Empty as those of the bind."""
    handle.bound_group = handle.vertex_group
    handle.bound_empty = handle.empty
    handle.bound_empty_recorded = True


def same_empty_as_bound(handle):
    """Whether the handle follows the object it followed at bind.

    A binding saved before Empties were recorded has none to compare: it counts as the same.
    """
    return not handle.bound_empty_recorded or handle.empty == handle.bound_empty
