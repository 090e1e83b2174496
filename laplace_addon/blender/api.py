"""The scripting API: ``deform_object``, and ``bind``, ``unbind``, ``reset``, ``apply``.

    from mathutils import Matrix
    from laplace_addon.blender import api     # from a checkout; see the README's
    info = api.deform_object(                 # Scripting section in an installed Blender
        bpy.data.objects["Bar"], anchors="fixed",
        handles={"tip": Matrix.Translation((0, 0, 1))}, method="arap")

    api.bind(bar)        # what the Bind button does, from bar.laplace_deform
    api.reset(bar)       # rest shape back, Empties back to their reference poses

None needs an operator context; the operators only wrap them. Every failure
raises ``DeformError`` (a ``ValueError``) with a message meant for the user,
before anything is written: the mesh stays as it was.
"""

import time
from collections.abc import Mapping

import numpy as np

from ..core import LaplacianDeformer
from ..core.affine import transformed
from ..core.distortion import Distortion
from ..core.options import default
from ..core.symmetry import DEFAULT_TOLERANCE, mirrored_transforms, symmetrized_keeping
from . import distortion, lifecycle, refinement, session, stored
from .checks import as_matrix, check_single_user, check_writable, selection_roles, triangles_of
from .errors import DeformError
from .options import deform_options
from .roles import constraints_from_roles, mirrored_constraints

_ITERATIONS, _TOLERANCE = default("max_iterations"), default("tolerance")

__all__ = [
    "DeformError",
    "apply",
    "apply_as_shape_key",
    "bind",
    "deform_object",
    "reset",
    "unbind",
]


def bind(obj, progress=None):
    """Bind mesh object `obj` from its ``obj.laplace_deform`` settings, as the Bind button does.

    Factors the system, stores the rest shape, the vertex roles and each
    Empty's reference pose; then moving the Empties deforms the mesh (Live).
    A handle unchanged since an earlier Bind keeps its reference pose.
    `progress(fraction)`, when given, is called between stages.

    Returns
    -------
    dict: object, unknowns, handles (count), overlap (anchor vertices that a
    handle took over), method, backend, lse_solver ("" unless ``lse``),
    drag_model (what a drag runs, "iterations" or "subspace"; "" unless ``arap``),
    bind_seconds, symmetry (the mirror axis, "" when off), mirror_gap (the
    largest gap of the mirror match, a fraction of the bounding-box diagonal),
    and status: "" or why the Empties' current poses did not solve (bound all
    the same; the mesh then shows its rest shape), or that the reduced drag model
    did not fit in memory (drags then run the full iterations; drag_model says so).
    """
    binding = lifecycle.bind(obj, progress)
    stats = binding.deformer.stats
    settings = obj.laplace_deform
    return {
        "object": obj.name,
        "unknowns": stats.unknowns,
        "handles": len(settings.handles),
        "overlap": settings.overlap_count,
        "method": stats.method,
        "backend": stats.backend,
        "lse_solver": stats.lse_solver,
        "drag_model": stats.drag_model,
        "bind_seconds": stats.bind_seconds,
        "symmetry": settings.symmetry_axis if settings.symmetry else "",
        "mirror_gap": settings.mirror_gap,
        "status": settings.status,
    }


def unbind(obj):
    """Restore the rest shape and drop the binding and its stored data.

    Returns "" or a warning: when the vertices, faces or positions were edited
    since bind, the rest shape is not restored and the mesh stays as it is; and
    the linked duplicates (objects sharing the mesh) unbound with it.
    """
    refinement.cancel(obj)
    return lifecycle.unbind(obj) or ""


def reset(obj):
    """Write the rest shape, and put each handle's Empty back at its reference pose."""
    refinement.cancel(obj)
    lifecycle.reset(obj)


def apply(obj):
    """Keep the current shape as the new rest shape and drop the binding.

    The Empties' current poses become their reference poses: Bind again and
    nothing moves. Returns "" or a note naming the linked duplicates (objects
    sharing the mesh) unbound with it.
    """
    refinement.cancel(obj)
    return lifecycle.apply(obj) or ""


def apply_as_shape_key(obj, name="Laplace Edit"):
    """Keep the current shape as a shape key `name` and drop the binding.

    The rest shape stays (as the Basis; a mesh without keys gets one), and the
    key, relative to it, shows the edit at its value. Blender adds a suffix to
    a name already taken. Returns the key's name, and "" or a note naming the
    linked duplicates (objects sharing the mesh) unbound with it.
    """
    refinement.cancel(obj)
    kept, note = lifecycle.apply_as_shape_key(obj, name)
    return kept, note or ""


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
    iterations=_ITERATIONS,
    tolerance=_TOLERANCE,
    keep_negative_weights=False,
    backend=None,
    lse_solver=None,
    symmetry=None,
    symmetry_tolerance=DEFAULT_TOLERANCE,
):
    """Deform mesh object `obj` from its rest shape and write the result.

    Parameters
    ----------
    obj : bpy.types.Object, a mesh in Object Mode; with shape keys (or its
        ``output`` setting "SHAPE_KEY") the result goes into its "Laplace" shape
        key, from the Basis as the rest shape (``shape_keys``)
    anchors : str, vertex group that stays at rest
    handles : dict {vertex group name: 4×4 matrix}; each group's rest positions
        are transformed by its matrix (``mathutils.Matrix`` or nested sequences,
        acting on column vectors) in the object's local space
    method : "naive" | "lse" | "arap"
    roi : optional str, vertex group of the only vertices allowed to move
    weights : "cotangent" | "uniform"
    constraints : "hard" | "soft", with `soft_weight` the penalty weight
    iterations, tolerance : ARAP's Newton iteration cap and its stopping rule, the
        largest vertex step relative to the bounding-box diagonal; the defaults
        converge (``core.options``), the result is never the interactive shape
    keep_negative_weights : ARAP with cotangent weights: keep the negative
        weights of obtuse triangles as libigl does instead of raising them to zero
    backend : "auto" | "supernodal" | "cholmod" | "superlu", or None for the add-on preferences
    lse_solver : "auto" | "direct" | "iterative" (``lse`` only), or None for the
        add-on preferences
    symmetry : None, or "X" | "Y" | "Z" for a mesh symmetric across that local
        axis: each handle's mirror image moves by the mirrored matrix S M S
    symmetry_tolerance : the largest accepted gap of the mirror match, a
        fraction of the bounding-box diagonal

    The first call stores the current shape as the rest shape (a hidden point
    attribute); later calls start from it, so the same arguments give the same
    mesh. ``reset`` puts it back, ``apply`` keeps the current shape as the new rest.

    Returns
    -------
    dict: object, vertices, triangles, anchors, overlap (anchor vertices that a
    handle took over), handles {name: vertex count}, method, backend,
    lse_solver ("" unless ``lse``), bind_seconds, solve_seconds, iterations,
    max_residual, energy, mirror_gap (0 without symmetry), and the engine's full ``stats``.

    Raises
    ------
    DeformError (a ValueError) on bad input; nothing is written then.
    """
    check_writable(obj)
    if handles is not None and not isinstance(handles, Mapping):
        raise DeformError(
            "handles must be a dict {vertex group name: 4×4 matrix}, "
            f"got {type(handles).__name__} {handles!r:.40}"
        )
    check_single_user(obj)
    handles = dict(handles or {})
    names = list(handles)
    matrices = (
        np.stack([as_matrix(handles[name], f"handle '{name}'") for name in names])
        if names
        else None
    )
    rest = stored.rest_positions(obj)
    roles, overlap = selection_roles(obj, anchors, names, roi)
    layout = constraints_from_roles(roles)
    symmetry_setting = None if symmetry is None else (symmetry, symmetry_tolerance)
    mirror = lifecycle.find_symmetry(obj, rest, symmetry_setting)
    if mirror is not None:
        layout = mirrored_constraints(layout, mirror, len(names))
        matrices = np.concatenate([matrices, mirrored_transforms(mirror, matrices)])
        # A last handle whose mirror image it holds itself adds no group.
        matrices = matrices[: int(layout.handle_ids.max()) + 1]
    triangles = triangles_of(obj)
    start = time.perf_counter()
    try:
        options = deform_options(
            method=method,
            weights=weights,
            constraints=constraints,
            soft_weight=soft_weight,
            iterations=iterations,
            tolerance=tolerance,
            keep_negative_weights=keep_negative_weights,
            backend=backend,
            lse_solver=lse_solver,
        )
        deformer = LaplacianDeformer(
            rest, triangles, layout.anchors, layout.handles, roi=layout.roi, **options.as_dict()
        )
        targets = transformed(
            rest[layout.handles], layout.handle_ids, np.asarray(matrices, dtype=np.float64)
        )
        positions = deformer.deform(targets, warm_start=False)
        if mirror is not None:
            kept = session.kept_vertices(layout, len(positions))
            positions = symmetrized_keeping(mirror, positions, kept)
    except ValueError as error:
        raise DeformError(f"cannot deform '{obj.name}': {error}") from error
    total_seconds = time.perf_counter() - start
    stored.as_stored(obj, positions)  # refused before storing anything
    if not stored.has_rest(obj):
        stored.store_rest(obj, rest)
    stored.write_shape(obj, positions)
    distortion.write(obj, positions, lambda kind: Distortion(rest, triangles, kind))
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
        "mirror_gap": 0.0 if mirror is None else lifecycle.relative_gap(mirror, rest),
        "stats": stats.as_dict(),
    }
