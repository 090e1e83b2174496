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

import bpy
import mathutils
import numpy as np

from ..core.symmetry import find_mirror
from . import bound, distortion, mesh_io, preferences, session, shape_keys, stored
from .checks import (
    check_single_user,
    check_writable,
    mesh_users,
    selection_roles,
    triangles_of,
)
from .errors import DeformError, unexpected
from .guard import handlers_paused
from .options import deform_options
from .poses import (
    check_bound_handles,
    check_evaluated,
    check_handles,
    handle_deltas,
    inverse,
    kept_reference,
    local_matrix,
    matrices_close,
    mesh_size,
    record_reference,
    reference_holding_shown,
)


def options_for(obj):
    """The ``DeformOptions`` of `obj`'s settings and the preferences; ``DeformError`` if refused."""
    try:
        return deform_options(obj.laplace_deform)
    except ValueError as error:
        raise DeformError(f"the solver settings of '{obj.name}': {error}") from None


def symmetry_of(settings):
    """(axis name, tolerance) of an object's symmetry setting, or None when it is off."""
    return (settings.symmetry_axis, settings.symmetry_tolerance) if settings.symmetry else None


def find_symmetry(obj, rest, symmetry):
    """The ``core.symmetry.Mirror`` of `obj`'s (n, 3) `rest` for `symmetry`, or None.

    `symmetry` is None or (axis name, tolerance), as ``symmetry_of`` gives.
    Raises ``DeformError`` naming the axis when the rest shape is not symmetric
    across it within the tolerance.
    """
    if symmetry is None:
        return None
    axis, tolerance = symmetry
    try:
        return find_mirror(rest, axis, tolerance)
    except ValueError as error:
        raise DeformError(
            f"'{obj.name}' cannot be mirrored across its local {axis}: {error}"
        ) from None


def relative_gap(mirror, rest):
    """The mirror's largest gap as a fraction of the (n, 3) rest shape's bounding-box diagonal."""
    diagonal = float(np.linalg.norm(np.ptp(rest, axis=0))) or 1.0
    return mirror.largest_gap / diagonal


def fits(binding, obj):
    """Whether `binding` is what `obj`'s solver options and symmetry setting build now."""
    return binding.fits(options_for(obj)) and binding.symmetry == symmetry_of(obj.laplace_deform)


def options_changed(obj):
    """True when `obj` has a binding built with options its settings no longer ask for."""
    binding = session.lookup_any(obj)
    if binding is None:
        return False
    try:
        return not fits(binding, obj)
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
    signature = session.trusted_topology(mesh, counts)
    if signature is None:
        signature = mesh_io.topology_signature(mesh)
        if signature == stored.rest_topology(obj):
            stored.check_unedited(obj)
            check_membership(obj, mesh_io.read_point_ints(mesh, stored.ROLE_ATTRIBUTE))
        session.trust_topology(mesh, counts, signature)
    return signature


def set_status(obj, message, note=False):
    """Show `message` ("" for none) as `obj`'s panel status, and redraw the sidebars.

    A `note` is shown as information, not as an error: nothing is wrong yet.

    Written only on change (a property write triggers another depsgraph update).
    A write from a handler or the message bus sends no notifier, so the 3D
    Views are tagged for redraw: otherwise a cleared status stays on screen
    until something else redraws the sidebar.
    """
    settings = obj.laplace_deform
    if settings.status == message and settings.status_is_note == note:
        return
    with handlers_paused():
        settings.status = message
        settings.status_is_note = note
    redraw_sidebars()


def redraw_sidebars():
    """Tag every 3D View for redraw (a write from a handler or timer sends no notifier)."""
    window_manager = bpy.context.window_manager
    for window in window_manager.windows if window_manager is not None else ():
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def check_membership(obj, bound_roles):
    """Raise ``DeformError`` unless the groups give each vertex the (n,) role it had at bind.

    Vertices assigned to or removed from the anchor, region or a handle group
    since Bind would otherwise be ignored. The roles are read again from the
    groups (one evaluation) and compared with the stored ones, vectorized;
    ``current_topology`` does it only after a geometry update, which a group
    edit is, so a drag pays nothing for it.
    """
    settings = obj.laplace_deform
    roles, _ = selection_roles(
        obj,
        settings.anchor_group,
        [handle.vertex_group for handle in settings.handles],
        settings.roi_group,
    )
    if bound_roles is None or not np.array_equal(roles, bound_roles):
        raise DeformError(
            f"the vertex groups of '{obj.name}' changed since it was bound (vertices assigned "
            "or removed, or another anchor or region group): Bind again"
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
    check_single_user(obj)
    check_handles(obj)
    check_evaluated(obj)
    settings = obj.laplace_deform
    rest = stored.rest_positions(obj)
    # Without a stored rest the mesh shows its rest shape; with one (bound, or
    # deformed once by Deform) it may show another.
    rest_stored = stored.has_rest(obj)
    shown = shape_keys.shown_positions(obj) if rest_stored else None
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
    mirror = find_symmetry(obj, rest, symmetry_of(settings))
    report(0.3)
    topology = mesh_io.topology_signature(obj.data)
    session.trust_topology(obj.data, mesh_io.element_counts(obj.data), topology)
    try:
        binding = session.Binding.build(
            rest,
            triangles,
            roles,
            topology,
            len(settings.handles),
            options,
            mirror,
            symmetry_of(settings),
        )
    except ValueError as error:
        raise DeformError(f"cannot bind '{obj.name}': {error}") from error
    # Bind builds what a drag needs, so that the first drag's frame does not wait; a
    # rebind from the file (loading, undo, a changed setting) leaves it to the first
    # drag, which may never come. Without the memory for it the binding stands and
    # drags run the full iterations (the engine falls back to them).
    drag_note = ""
    try:
        binding.deformer.prepare_drag()
    except MemoryError:
        drag_note = "Out of memory for the reduced drag model: drags run the full iterations"
    report(0.9)

    with handlers_paused():
        if not rest_stored:
            stored.store_rest(obj, rest)
        stored.store_roles(obj, roles)
        for handle, pose in zip(settings.handles, reference_poses, strict=True):
            stored.set_reference(handle, pose)
            stored.record_bound(handle)
        stored.write_shape(obj, rest)
        distortion.write_rest(obj)
        session.store(obj, binding)
        settings.is_bound = True
        bound.add(obj)
        settings.overlap_count = overlap
        settings.mirror_gap = relative_gap(mirror, rest) if mirror is not None else 0.0
        settings.bind_seconds = binding.deformer.stats.bind_seconds
        settings.solve_seconds = 0.0
        settings.last_iterations = 0
        settings.max_residual = 0.0
        settings.status = ""
    size = mesh_size(obj)
    posed = any(
        not matrices_close(current, reference, size)
        for current, reference in zip(current_poses, reference_poses, strict=True)
    )
    if posed:
        try:
            solve_live(obj)
        except DeformError as error:  # bound all the same: the status says why it shows rest
            set_status(obj, str(error))
        except MemoryError as error:
            set_status(obj, str(unexpected(obj, error)))
    if drag_note and not settings.status:  # a failed solve's status says more
        set_status(obj, drag_note, note=True)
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
    check_membership(obj, saved.roles)
    # read has just verified what current_topology would, so its result is trusted
    # as is: verifying again would hash the faces and sign the positions twice.
    session.trust_topology(mesh, mesh_io.element_counts(mesh), saved.topology)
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
            find_symmetry(obj, saved.rest, symmetry_of(settings)),
            symmetry_of(settings),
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
    # Another mesh swapped in (the data-block menu, Link Object Data) is rebuilt from
    # what it stores, or refused when it stores nothing.
    if (
        binding is None
        or binding.mesh_uid != obj.data.session_uid
        or not fits(binding, obj)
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
    check_single_user(obj)
    check_handles(obj)
    check_evaluated(obj, depsgraph)
    check_bound_handles(obj)
    deltas, local_matrices = handle_deltas(obj, depsgraph)
    cached = session.lookup_any(obj)
    if cached is not None and not fits(cached, obj):
        return deltas, local_matrices, True  # a solver setting changed: show its result now
    size = mesh_size(obj)
    due = not all(
        stored.is_recorded(handle.solved_matrix)
        and matrices_close(current, stored.pose(handle.solved_matrix), size)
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
    # So is a warm-started one (a script's update): converged, but from what came
    # before, and a rendered frame must not depend on it. A refined one is kept:
    # the refinement solved cold (refinement.py), as the frame change would.
    due = due or (
        not interactive
        and shown is not None
        and (
            shown.deformer.stats.result == "interactive"
            or (warm_start is False and shown.shown_warm)
        )
    )
    if not due and not force:
        set_status(obj, "")  # the object is solvable again and its shape current
        return False
    binding = current_binding(obj)
    if warm_start is None:
        warm_start = preferences.current().warm_start
    identity = np.eye(4)
    size = mesh_size(obj)
    if all(matrices_close(delta, identity, size) for delta in deltas):
        # Every handle at its bind pose: the rest shape is the exact minimizer, and
        # the next drag starts from it, not from where the last one left the engine.
        positions = binding.deformer.rest
        binding.deformer.forget_warm_start()
        binding.shown_warm = False
    else:
        try:
            positions = binding.solve(deltas, warm_start=warm_start, interactive=interactive)
        except ValueError as error:  # an iterative solve that did not converge
            raise DeformError(f"cannot solve '{obj.name}': {error}") from error
        binding.shown_warm = bool(warm_start) and binding.options.method == "arap"
    write_solved(obj, binding, positions)
    with handlers_paused():
        for handle, current in zip(settings.handles, local_matrices, strict=True):
            stored.set_solved(handle, current)
    set_status(obj, "")
    return True


def write_solved(obj, binding, positions):
    """Write (n, 3) `positions` solved by `binding`, their distortion and its figures."""
    stored.write_shape(obj, positions)
    with handlers_paused():
        distortion.write(obj, positions, binding.distortion)
        _record_stats(obj.laplace_deform, binding)


def reset(obj):
    """Back to the rest shape, and the Empties back to their bind transforms."""
    check_writable(obj)
    check_single_user(obj)
    check_evaluated(obj)
    settings = obj.laplace_deform
    if not stored.has_rest(obj):
        raise DeformError(
            f"nothing to reset: '{obj.name}' has no stored rest shape (not bound or deformed "
            "since its last Apply or Unbind)"
        )
    _check_shared_empties(obj)
    rest = stored.rest_positions(obj)
    world = np.array(obj.matrix_world)
    shown = session.lookup_any(obj)
    if shown is not None:
        # The next move starts afresh from the rest shape shown, not from the last drag's.
        shown.deformer.forget_warm_start()
        shown.shown_warm = False
    with handlers_paused():
        stored.write_shape(obj, rest)
        distortion.write_rest(obj)
        for handle in settings.handles:
            if handle.empty is not None and stored.is_recorded(handle.bind_matrix):
                bind_world = world @ stored.pose(handle.bind_matrix)
                handle.empty.matrix_world = mathutils.Matrix(bind_world.tolist())
                handle.solved_matrix = handle.bind_matrix
    set_status(obj, "")


def _check_shared_empties(obj):
    """Raise ``DeformError`` if two handles share an Empty with different reference poses.

    No pose of that Empty gives both handles their rest: Reset would leave the
    mesh off its rest shape at the next update.
    """
    size = mesh_size(obj)
    first_handle = {}
    for number, handle in enumerate(obj.laplace_deform.handles, start=1):
        if handle.empty is None or not stored.is_recorded(handle.bind_matrix):
            continue
        key = handle.empty.session_uid
        if key not in first_handle:
            first_handle[key] = (number, handle)
            continue
        first_number, first = first_handle[key]
        references = stored.pose(first.bind_matrix), stored.pose(handle.bind_matrix)
        if not matrices_close(*references, size):
            raise DeformError(
                f"handles {first_number} ('{first.vertex_group}') and {number} "
                f"('{handle.vertex_group}') of '{obj.name}' share the Empty '{handle.empty.name}' "
                "with different reference poses, so no pose of it gives the rest shape: give "
                "each handle its own Empty and Bind again, or Unbind to restore the rest shape"
            )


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
            distortion.write_rest(obj)
            shape_keys.remove(obj)  # a shape-key output: the Basis is the rest shape
        stopped = _forget(obj)
    return " ".join(note for note in (warning, _stopped_note(stopped)) if note) or None


def apply(obj):
    """Keep the current shape as the new rest and drop the binding.

    With a shape-key output, the Laplace key's displacement goes into every
    other key and the key is removed (``shape_keys.apply_into_basis``).
    Returns None, or a note naming the linked duplicates unbound with it.
    """
    check_writable(obj)
    with handlers_paused():
        shape_keys.apply_into_basis(obj)
        return _forget_keeping_pose(obj)


def apply_as_shape_key(obj, name):
    """Keep the current shape as the shape key `name` and drop the binding.

    The rest shape (the Basis) stays; the key, at its value, shows the edit.
    Returns the key's name, and None or a note naming the linked duplicates unbound with it.
    """
    check_writable(obj)
    current = shape_keys.shown_positions(obj)
    rest = stored.rest_positions(obj)
    with handlers_paused():
        kept = shape_keys.keep_as_shape_key(obj, name, rest, current)
        return kept, _forget_keeping_pose(obj)


def _forget_keeping_pose(obj):
    """``_forget``, with the Empties' current pose as the one for the (new) rest shape."""
    stopped = _forget(obj)
    for handle in obj.laplace_deform.handles:
        if handle.empty is not None:
            record_reference(obj, handle)
    return _stopped_note(stopped)


def _forget(obj):
    """Drop the binding of `obj`'s mesh, and of every object sharing it; their names."""
    stored.drop(obj)
    stopped = []
    for user in mesh_users(obj):
        session.forget(user)
        settings = user.laplace_deform
        if user != obj and settings.is_bound:
            stopped.append(user.name)
        settings.is_bound = False
        settings.overlap_count = 0
        # The figures described the binding: "Not bound" shows none.
        settings.bind_seconds = 0.0
        settings.solve_seconds = 0.0
        settings.last_iterations = 0
        settings.max_residual = 0.0
        set_status(user, "")
    return stopped


def _stopped_note(stopped):
    if not stopped:
        return None
    names = ", ".join(repr(name) for name in stopped)
    return f"also unbound, as they share this mesh (linked duplicates): {names}"
