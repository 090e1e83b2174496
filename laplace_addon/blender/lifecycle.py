"""Bind, live solve, reset, apply and unbind an object from its ``laplace_deform`` settings.

Handle transforms are taken in the mesh object's local space: with W the mesh
object's world matrix, E_k the Empty's and B_k the Empty's local matrix at
bind (``W⁻¹ E_k`` then), handle k's vertices move by

    D_k = (W⁻¹ E_k) B_k⁻¹

applied to their rest positions. Moving the mesh object together with its
Empties therefore deforms nothing; moving an Empty alone pulls its handle.

The operators call these functions and turn ``DeformError`` into ``report()``;
the handlers call ``solve_live`` and put a failure in ``settings.status``.
"""

import mathutils
import numpy as np

from ..core.rigid_fit import rigid_fit
from . import mesh_io, preferences, session
from .api import (
    REST_TOPOLOGY_KEY,
    DeformError,
    check_unedited,
    check_writable,
    drop_rest,
    has_stored_rest,
    rest_positions,
    selection_roles,
    solver_options,
    store_rest,
    write_deformed,
)
from .guard import handlers_paused
from .session import ROLE_ATTRIBUTE, ROLE_FIRST_HANDLE

# Two handle matrices closer than this (relative to their size) count as equal:
# an Empty's matrix comes back about 1e-7 off after an update that did not move it.
MATRIX_TOLERANCE = 1e-5


def matrix_from_row_major(values):
    return np.asarray(values, dtype=np.float64).reshape(4, 4)


def is_recorded(values):
    """False for the all-zero default of a stored matrix property."""
    return bool(np.any(np.asarray(values, dtype=np.float64)))


def matrices_close(a, b):
    scale = max(1.0, float(np.abs(a).max()), float(np.abs(b).max()))
    return float(np.abs(a - b).max()) <= MATRIX_TOLERANCE * scale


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
    _set_reference(handle, local_matrix(obj, handle.empty))


def _set_reference(handle, pose):
    """Keep `pose`, a local-space Empty matrix, as the one that stands for the rest shape."""
    values = pose.ravel()
    handle.bind_matrix = values
    handle.solved_matrix = values


def check_handles(obj):
    """Raise ``DeformError`` unless every handle has an Empty and an existing vertex group."""
    settings = obj.laplace_deform
    if len(settings.handles) == 0:
        raise DeformError(f"'{obj.name}' has no handles: add one first")
    for number, handle in enumerate(settings.handles, start=1):
        label = f"handle {number} ('{handle.vertex_group}')"
        if handle.empty is None:
            raise DeformError(f"{label} of '{obj.name}' has no Empty: was it deleted?")
        if handle.vertex_group not in obj.vertex_groups:
            raise DeformError(
                f"{label} of '{obj.name}': the vertex group no longer exists (deleted or renamed?)"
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
        if not _same_empty_as_bound(handle):
            was = (
                f"'{handle.bound_empty.name}'" if handle.bound_empty else "an object since deleted"
            )
            raise DeformError(
                f"handle {number} of '{obj.name}' follows '{handle.empty.name}' but followed "
                f"{was} at bind: Bind again"
            )


def _same_empty_as_bound(handle):
    # A binding saved before Empties were recorded has none to compare: it counts as the same.
    return not handle.bound_empty_recorded or handle.empty == handle.bound_empty


def _kept_reference(settings, handle):
    """The reference pose a Bind keeps for `handle`, or None when it needs a new one.

    Binding again an object that is bound (to add a handle, or after changing a
    group) keeps the reference poses of the handles that are unchanged since,
    so that their Empties' current poses still mean what they meant and the
    shape does not jump back to rest.
    """
    unchanged = (
        settings.is_bound
        and handle.vertex_group == handle.bound_group
        and _same_empty_as_bound(handle)
        and is_recorded(handle.bind_matrix)
    )
    return matrix_from_row_major(handle.bind_matrix) if unchanged else None


def _reference_holding_shown(obj, handle, current, rest, shown):
    """The reference pose that holds the handle's vertices where the mesh shows them.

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
    """(k, 4, 4) local-space motions D_k of the handles since bind, and the local matrices."""
    settings = obj.laplace_deform
    locals_, deltas = [], []
    for handle in settings.handles:
        if not is_recorded(handle.bind_matrix):
            raise DeformError(
                f"handle '{handle.vertex_group}' of '{obj.name}' has no reference pose yet: "
                "Bind (or Apply) records where its Empty stands for the rest shape"
            )
        current = local_matrix(obj, handle.empty, depsgraph)
        locals_.append(current)
        reference = inverse(
            matrix_from_row_major(handle.bind_matrix), f"'{handle.empty.name}' at bind"
        )
        deltas.append(current @ reference)
    return np.stack(deltas), np.stack(locals_)


def current_topology(obj):
    """`obj`'s topology signature, verified again only after a foreign geometry change.

    The handlers report every geometry update (``session.geometry_updated``);
    the element counts are compared on every call, so a change of counts is
    never missed even before its update arrives. Verifying also checks that
    the positions are still those Laplace wrote (``check_unedited``) unless the
    topology itself changed, which the rest shape's check reports.
    """
    mesh = obj.data
    counts = mesh_io.element_counts(mesh)
    signature = session.trusted_topology(mesh.name, counts)
    if signature is None:
        signature = mesh_io.topology_signature(mesh)
        if signature == mesh.get(REST_TOPOLOGY_KEY):
            check_unedited(obj)
        session.trust_topology(mesh.name, counts, signature)
    return signature


def solver_settings(settings):
    """The ``LaplacianDeformer`` keyword arguments that `settings` and the preferences ask for."""
    return solver_options(
        settings.method,
        settings.weights,
        settings.constraints,
        settings.soft_weight,
        settings.iterations,
        settings.tolerance,
        settings.keep_negative_weights,
        None,
        None,
    )


def _record_stats(settings, binding, bind_seconds=None):
    stats = binding.deformer.stats
    if bind_seconds is not None:
        settings.bind_seconds = bind_seconds
    settings.solve_seconds = stats.solve_seconds
    settings.last_iterations = stats.iterations
    settings.max_residual = stats.max_residual


def bind(obj, progress=None):
    """Factor the system for `obj`'s settings, store roles, rest and reference poses.

    A handle unchanged since the previous Bind of a bound object keeps its
    reference pose (``_kept_reference``). Any other handle's reference is the
    pose that puts its vertices, by the rigid motion that fits them best, where
    the mesh shows them now (``_reference_holding_shown``): its Empty's current
    pose for a mesh at rest, and for one posed (a handle added or regrouped
    mid-pose, or a Deform result) the pose that keeps the shape. The mesh then
    shows the solution for the Empties' current poses, the rest shape when they
    are all at their references; if that solve fails, the binding stands and
    the status says why the mesh shows its rest shape.
    `progress(fraction)` is called between stages when given. Returns the binding.
    """
    report = progress or (lambda _fraction: None)
    check_writable(obj)
    check_handles(obj)
    settings = obj.laplace_deform
    rest = rest_positions(obj)
    # Without a stored rest the mesh shows its rest shape; with one (bound, or
    # deformed once by Deform) it may show another.
    rest_stored = has_stored_rest(obj)
    shown = mesh_io.read_positions(obj.data) if rest_stored else None
    current_poses, reference_poses = [], []
    for handle in settings.handles:
        current = local_matrix(obj, handle.empty)
        reference = _kept_reference(settings, handle)
        if reference is None and shown is None:
            reference = current
        elif reference is None:
            reference = _reference_holding_shown(obj, handle, current, rest, shown)
        # A reference pose that cannot be inverted would fail every later move.
        inverse(reference, f"'{handle.empty.name}'")
        current_poses.append(current)
        reference_poses.append(reference)
    report(0.1)
    roles, overlap = selection_roles(
        obj,
        settings.anchor_group,
        [handle.vertex_group for handle in settings.handles],
        settings.roi_group,
    )
    triangles = mesh_io.loop_triangles(obj.data)
    if len(triangles) == 0:
        raise DeformError(f"'{obj.name}' has no faces to deform")
    report(0.3)
    topology = mesh_io.topology_signature(obj.data)
    session.trust_topology(obj.data.name, mesh_io.element_counts(obj.data), topology)
    try:
        binding = session.Binding.build(
            rest, triangles, roles, topology, len(settings.handles), **solver_settings(settings)
        )
    except ValueError as error:
        raise DeformError(f"cannot bind '{obj.name}': {error}") from error
    report(0.9)

    with handlers_paused():
        if not rest_stored:
            store_rest(obj, rest)
        mesh_io.write_point_ints(obj.data, ROLE_ATTRIBUTE, roles)
        for handle, pose in zip(settings.handles, reference_poses, strict=True):
            _set_reference(handle, pose)
            handle.bound_group = handle.vertex_group
            handle.bound_empty = handle.empty
            handle.bound_empty_recorded = True
        write_deformed(obj, rest)
        session.store(obj, binding)
        settings.is_bound = True
        settings.overlap_count = overlap
        settings.bind_seconds = binding.deformer.stats.bind_seconds
        settings.solve_seconds = 0.0
        settings.last_iterations = 0
        settings.max_residual = 0.0
        settings.status = ""
    posed = any(
        not matrices_close(current, reference)
        for current, reference in zip(current_poses, reference_poses, strict=True)
    )
    if posed:
        try:
            solve_live(obj)
        except DeformError as error:  # bound all the same: the status says why it shows rest
            with handlers_paused():
                settings.status = str(error)
    report(1.0)
    return binding


def rebind_from_file(obj):
    """The binding rebuilt from the rest shape and roles stored on the mesh.

    Raises ``DeformError`` unless the mesh still has the rest shape's topology
    and the positions Laplace last wrote, checked now whatever was trusted.
    """
    settings = obj.laplace_deform
    mesh = obj.data
    roles = mesh_io.read_point_ints(mesh, ROLE_ATTRIBUTE)
    if roles is None or not has_stored_rest(obj):
        raise DeformError(f"'{obj.name}' lost its stored binding data: Bind again")
    rest = rest_positions(obj)
    # rest_positions has just verified what current_topology would, so its result is
    # trusted as is: verifying again would hash the faces and sign the positions twice.
    topology = mesh[REST_TOPOLOGY_KEY]
    session.trust_topology(mesh.name, mesh_io.element_counts(mesh), topology)
    handle_count = int(roles.max()) - ROLE_FIRST_HANDLE + 1
    if handle_count != len(settings.handles):
        raise DeformError(
            f"'{obj.name}' was bound with {max(handle_count, 0)} handle(s) and now has "
            f"{len(settings.handles)}: Bind again"
        )
    try:
        binding = session.Binding.build(
            rest,
            mesh_io.loop_triangles(mesh),
            roles,
            topology,
            handle_count,
            **solver_settings(settings),
        )
    except ValueError as error:
        raise DeformError(f"cannot rebind '{obj.name}': {error}") from error
    session.store(obj, binding)
    settings.bind_seconds = binding.deformer.stats.bind_seconds
    return binding


def current_binding(obj):
    """The session's binding of `obj` for its current topology and settings.

    Rebuilt from the file when there is none (after loading or undo) or when
    the solver settings (method, weights, constraints, iterations, tolerance,
    negative weights, backend, lse solver) changed since it was built: those apply
    at the next update, while groups and handles need Bind again.
    """
    binding = session.lookup_any(obj)
    # A rebuild verifies the topology and positions itself, so they are checked here
    # only to keep a binding: checking first would read and sign the positions twice.
    if (
        binding is None
        or binding.options != solver_settings(obj.laplace_deform)
        or binding.topology != current_topology(obj)
    ):
        binding = rebind_from_file(obj)
    if binding.handle_count != len(obj.laplace_deform.handles):
        raise DeformError(f"the handles of '{obj.name}' changed since it was bound: Bind again")
    return binding


def _live_state(obj, depsgraph):
    """(deltas, local matrices, whether a solve is due) of `obj`'s handles; see ``needs_solve``."""
    settings = obj.laplace_deform
    check_writable(obj)
    check_handles(obj)
    check_bound_handles(obj)
    deltas, local_matrices = handle_deltas(obj, depsgraph)
    cached = session.lookup_any(obj)
    if cached is not None and cached.options != solver_settings(settings):
        return deltas, local_matrices, True  # a solver setting changed: show its result now
    due = not all(
        is_recorded(handle.solved_matrix)
        and matrices_close(current, matrix_from_row_major(handle.solved_matrix))
        for handle, current in zip(settings.handles, local_matrices, strict=True)
    )
    return deltas, local_matrices, due


def needs_solve(obj, depsgraph=None):
    """True if a handle moved or a solver setting changed since `obj`'s last live solve.

    Costs no solve: it compares the handles' matrices with the recorded ones.
    Raises ``DeformError`` when the object cannot be solved now.
    """
    return _live_state(obj, depsgraph)[2]


def solve_live(obj, depsgraph=None, force=False, warm_start=None):
    """Re-solve a bound object if a handle moved since the last solve. True if it solved.

    `warm_start` None follows the preferences (ARAP starts from the previous
    result, converging faster while dragging); frame changes pass False so a
    frame's shape does not depend on the frames played before it.

    Raises ``DeformError`` when the object cannot be solved now; the mesh is untouched.
    """
    settings = obj.laplace_deform
    deltas, local_matrices, due = _live_state(obj, depsgraph)
    if not due and not force:
        if settings.status:  # the object is solvable again and its shape current
            with handlers_paused():
                settings.status = ""
        return False
    binding = current_binding(obj)
    if warm_start is None:
        warm_start = preferences.current().warm_start
    identity = np.eye(4)
    if all(matrices_close(delta, identity) for delta in deltas):
        # Every handle at its bind pose: the rest shape is the exact minimizer.
        positions = binding.deformer.rest
    else:
        try:
            positions = binding.solve(deltas, warm_start=warm_start)
        except ValueError as error:  # an iterative solve that did not converge
            raise DeformError(f"cannot solve '{obj.name}': {error}") from error
    write_deformed(obj, positions)
    with handlers_paused():
        for handle, current in zip(settings.handles, local_matrices, strict=True):
            handle.solved_matrix = current.ravel()
        _record_stats(settings, binding)
        if settings.status:
            settings.status = ""
    return True


def reset(obj):
    """Back to the rest shape, and the Empties back to their bind transforms."""
    check_writable(obj)
    settings = obj.laplace_deform
    if not has_stored_rest(obj):
        raise DeformError(f"'{obj.name}' has no stored rest shape: it was never deformed")
    rest = rest_positions(obj)
    world = np.array(obj.matrix_world)
    with handlers_paused():
        write_deformed(obj, rest)
        for handle in settings.handles:
            if handle.empty is not None and is_recorded(handle.bind_matrix):
                bind_world = world @ matrix_from_row_major(handle.bind_matrix)
                handle.empty.matrix_world = mathutils.Matrix(bind_world.tolist())
                handle.solved_matrix = handle.bind_matrix
        settings.status = ""


def unbind(obj):
    """Restore the rest shape and drop the binding and its stored data.

    Returns None, or a warning when the rest shape could not be restored
    because the topology changed (the mesh is then left as it is).
    """
    check_writable(obj)
    warning = None
    try:
        rest = rest_positions(obj) if has_stored_rest(obj) else None
    except DeformError:
        rest = None
        warning = (
            f"the vertices, faces or positions of '{obj.name}' were edited since bind, so "
            "its rest shape is not restored: unbound, and the mesh stays as it is"
        )
    with handlers_paused():
        if rest is not None:
            write_deformed(obj, rest)
        _forget(obj)
    return warning


def apply(obj):
    """Keep the current shape as the new rest and drop the binding."""
    check_writable(obj)
    settings = obj.laplace_deform
    with handlers_paused():
        _forget(obj)
        for handle in settings.handles:
            if handle.empty is not None:
                # The Empties' current pose now corresponds to the (new) rest shape.
                record_reference(obj, handle)


def _forget(obj):
    session.forget(obj)
    drop_rest(obj)
    mesh_io.remove_attribute(obj.data, ROLE_ATTRIBUTE)
    settings = obj.laplace_deform
    settings.is_bound = False
    settings.overlap_count = 0
    settings.status = ""
