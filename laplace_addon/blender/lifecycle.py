"""The lifecycle of a binding: bind, live solve, reset, apply and unbind, from ``laplace_deform``.

- ``bind`` checks the object, factors the system for its settings (``session``),
  and stores the rest shape, roles and reference poses (``stored``);
- ``solve_live`` re-solves when a handle's Empty moved (``poses``), rebuilding
  the binding from the file after a load or undo (``rebind_from_file``) or when
  a solver setting that matters to the method changed;
- ``reset`` writes the rest shape and puts the Empties back; ``apply`` keeps the
  current shape as rest; ``unbind`` restores the rest shape; both drop the binding.

The scripting API (``api``) exposes them; the operators call that and turn
``DeformError`` into ``report()``; the handlers call ``solve_live`` through the
scheduler and put a failure in ``settings.status``. None needs an operator context.
"""

import mathutils
import numpy as np

from . import mesh_io, preferences, session, stored
from .checks import check_writable, selection_roles, triangles_of
from .errors import DeformError
from .guard import handlers_paused
from .options import deform_options
from .poses import (
    check_bound_handles,
    check_handles,
    handle_deltas,
    inverse,
    kept_reference,
    local_matrix,
    matrices_close,
    record_reference,
    reference_holding_shown,
)


def options_for(obj):
    """The ``DeformOptions`` of `obj`'s settings and the preferences; ``DeformError`` if refused."""
    try:
        return deform_options(obj.laplace_deform)
    except ValueError as error:
        raise DeformError(f"the solver settings of '{obj.name}': {error}") from None


def options_changed(obj):
    """True when `obj` has a binding built with options its settings no longer ask for."""
    binding = session.lookup_any(obj)
    if binding is None:
        return False
    try:
        return not binding.fits(options_for(obj))
    except DeformError:
        return True


def current_topology(obj):
    """`obj`'s topology signature, verified again only after a foreign geometry change.

    The handlers report every geometry update (``session.geometry_updated``);
    the element counts are compared on every call, so a change of counts is
    never missed even before its update arrives. Verifying also checks that
    the positions are still those Laplace wrote (``stored.check_unedited``) unless the
    topology itself changed, which the rest shape's check reports.
    """
    mesh = obj.data
    counts = mesh_io.element_counts(mesh)
    signature = session.trusted_topology(mesh.name, counts)
    if signature is None:
        signature = mesh_io.topology_signature(mesh)
        if signature == stored.rest_topology(obj):
            stored.check_unedited(obj)
        session.trust_topology(mesh.name, counts, signature)
    return signature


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
    reference pose (``poses.kept_reference``). Any other handle's reference is the
    pose that puts its vertices, by the rigid motion that fits them best, where
    the mesh shows them now (``poses.reference_holding_shown``): its Empty's current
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
    rest = stored.rest_positions(obj)
    # Without a stored rest the mesh shows its rest shape; with one (bound, or
    # deformed once by Deform) it may show another.
    rest_stored = stored.has_rest(obj)
    shown = mesh_io.read_positions(obj.data) if rest_stored else None
    current_poses, reference_poses = [], []
    for handle in settings.handles:
        current = local_matrix(obj, handle.empty)
        reference = kept_reference(settings, handle)
        if reference is None and shown is None:
            reference = current
        elif reference is None:
            reference = reference_holding_shown(obj, handle, current, rest, shown)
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
    triangles = triangles_of(obj)
    options = options_for(obj)
    report(0.3)
    topology = mesh_io.topology_signature(obj.data)
    session.trust_topology(obj.data.name, mesh_io.element_counts(obj.data), topology)
    try:
        binding = session.Binding.build(
            rest, triangles, roles, topology, len(settings.handles), options
        )
    except ValueError as error:
        raise DeformError(f"cannot bind '{obj.name}': {error}") from error
    report(0.9)

    with handlers_paused():
        if not rest_stored:
            stored.store_rest(obj, rest)
        stored.store_roles(obj, roles)
        for handle, pose in zip(settings.handles, reference_poses, strict=True):
            stored.set_reference(handle, pose)
            stored.record_bound(handle)
        stored.write_shape(obj, rest)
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
    saved = stored.read(obj)
    # read has just verified what current_topology would, so its result is trusted
    # as is: verifying again would hash the faces and sign the positions twice.
    session.trust_topology(mesh.name, mesh_io.element_counts(mesh), saved.topology)
    if saved.handle_count != len(settings.handles):
        raise DeformError(
            f"'{obj.name}' was bound with {saved.handle_count} handle(s) and now has "
            f"{len(settings.handles)}: Bind again"
        )
    options = options_for(obj)
    try:
        binding = session.Binding.build(
            saved.rest,
            mesh_io.loop_triangles(mesh),
            saved.roles,
            saved.topology,
            saved.handle_count,
            options,
        )
    except ValueError as error:
        raise DeformError(f"cannot rebind '{obj.name}': {error}") from error
    session.store(obj, binding)
    settings.bind_seconds = binding.deformer.stats.bind_seconds
    return binding


def current_binding(obj):
    """The session's binding of `obj` for its current topology and settings.

    Rebuilt from the file when there is none (after loading or undo) or when
    a solver setting or preference that matters to its method changed since it
    was built (``DeformOptions.relevant``): those apply at the next update, while
    groups and handles need Bind again.
    """
    binding = session.lookup_any(obj)
    # A rebuild verifies the topology and positions itself, so they are checked here
    # only to keep a binding: checking first would read and sign the positions twice.
    if (
        binding is None
        or not binding.fits(options_for(obj))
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
    if cached is not None and not cached.fits(options_for(obj)):
        return deltas, local_matrices, True  # a solver setting changed: show its result now
    due = not all(
        stored.is_recorded(handle.solved_matrix)
        and matrices_close(current, stored.pose(handle.solved_matrix))
        for handle, current in zip(settings.handles, local_matrices, strict=True)
    )
    return deltas, local_matrices, due


def needs_solve(obj, depsgraph=None):
    """True if a handle moved or a solver setting changed since `obj`'s last live solve.

    Costs no solve: it compares the handles' matrices with the recorded ones.
    Raises ``DeformError`` when the object cannot be solved now.
    """
    return _live_state(obj, depsgraph)[2]


def solve_live(obj, depsgraph=None, force=False, warm_start=None, interactive=False):
    """Re-solve a bound object if a handle moved since the last solve. True if it solved.

    `warm_start` None follows the preferences (ARAP starts from the previous
    result, converging faster while dragging); frame changes pass False, so a
    frame's shape does not depend on the frames played before it. `interactive`
    (a drag: the depsgraph handler and its timer) asks the engine for its fast
    shape (``LaplacianDeformer.deform``); every other solve is converged.

    Raises ``DeformError`` when the object cannot be solved now; the mesh is untouched.
    """
    settings = obj.laplace_deform
    deltas, local_matrices, due = _live_state(obj, depsgraph)
    shown = session.lookup_any(obj)
    # A drag's interactive shape is converged by the next frame change or render.
    due = due or (
        not interactive and shown is not None and shown.deformer.stats.result == "interactive"
    )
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
            positions = binding.solve(deltas, warm_start=warm_start, interactive=interactive)
        except ValueError as error:  # an iterative solve that did not converge
            raise DeformError(f"cannot solve '{obj.name}': {error}") from error
    stored.write_shape(obj, positions)
    with handlers_paused():
        for handle, current in zip(settings.handles, local_matrices, strict=True):
            stored.set_solved(handle, current)
        _record_stats(settings, binding)
        if settings.status:
            settings.status = ""
    return True


def reset(obj):
    """Back to the rest shape, and the Empties back to their bind transforms."""
    check_writable(obj)
    settings = obj.laplace_deform
    if not stored.has_rest(obj):
        raise DeformError(f"'{obj.name}' has no stored rest shape: it was never deformed")
    rest = stored.rest_positions(obj)
    world = np.array(obj.matrix_world)
    with handlers_paused():
        stored.write_shape(obj, rest)
        for handle in settings.handles:
            if handle.empty is not None and stored.is_recorded(handle.bind_matrix):
                bind_world = world @ stored.pose(handle.bind_matrix)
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
        rest = stored.rest_positions(obj) if stored.has_rest(obj) else None
    except DeformError:
        rest = None
        warning = (
            f"the vertices, faces or positions of '{obj.name}' were edited since bind, so "
            "its rest shape is not restored: unbound, and the mesh stays as it is"
        )
    with handlers_paused():
        if rest is not None:
            stored.write_shape(obj, rest)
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
    stored.drop(obj)
    settings = obj.laplace_deform
    settings.is_bound = False
    settings.overlap_count = 0
    settings.status = ""
