"""Operators under ``bpy.ops.laplace``: thin wrappers that poll, call the scripting API, report.

Bind, Unbind, Deform, Reset and Apply call ``api``'s functions of the same
names on the active mesh object. Each turns a ``DeformError`` into
``report({'ERROR'}, …)`` and ``{'CANCELLED'}`` (in background mode a script
sees ``RuntimeError("Error: …")``), and so does a ``MemoryError`` (a bind or a
solve too large for the machine); the called function has then written nothing.
"""

import bpy
import numpy as np
from mathutils import Matrix, Vector

from . import api, distortion, mesh_io, poses, preferences
from .checks import check_writable
from .errors import DeformError
from .options import setting_values


def _active_mesh(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "MESH" else None


class _ObjectOperator:
    """Poll: an active mesh object. ``run`` does the work and may raise DeformError."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _active_mesh(context) is not None

    def execute(self, context):
        obj = _active_mesh(context)
        try:
            message = self.run(context, obj)
        except DeformError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        except MemoryError:  # raised before anything is written (a bind, a solve)
            self.report({"ERROR"}, f"cannot {self.bl_label} '{obj.name}': out of memory")
            return {"CANCELLED"}
        if message:
            self.report({"INFO"}, message)
        return {"FINISHED"}


class LAPLACE_OT_add_handle(_ObjectOperator, bpy.types.Operator):
    """Make the selected vertices a handle: a new vertex group and an Empty at their centroid"""

    bl_idname = "laplace.add_handle"
    bl_label = "Add Handle"

    @classmethod
    def poll(cls, context):
        obj = _active_mesh(context)
        return obj is not None and obj.mode == "EDIT"

    def run(self, context, obj):
        # Never leaves Edit Mode: undoing an operator that leaves it, creates an
        # object and enters it again crashes Blender 4.3 (its bug, add-on or not).
        # update_from_editmode syncs the selection and positions to the mesh data.
        obj.update_from_editmode()
        mesh = obj.data
        selected = np.zeros(len(mesh.vertices), dtype=bool)
        mesh.vertices.foreach_get("select", selected)
        indices = np.flatnonzero(selected)
        if len(indices) == 0:
            raise DeformError(f"no vertices of '{obj.name}' are selected")
        group = obj.vertex_groups.new(name="Handle")
        _assign_selected(context, obj, group)
        centroid = mesh_io.read_positions(mesh)[indices].mean(axis=0)
        empty = bpy.data.objects.new(f"{obj.name} {group.name}", None)
        empty.empty_display_type = preferences.current().handle_display
        empty.empty_display_size = _display_size(obj, mesh)
        for collection in obj.users_collection:
            collection.objects.link(empty)
        # An unrotated, unscaled Empty: only its motion from here on counts.
        empty.matrix_world = Matrix.Translation(obj.matrix_world @ Vector(centroid.tolist()))
        settings = obj.laplace_deform
        handle = settings.handles.add()
        handle.vertex_group = group.name
        handle.empty = empty
        # The Empty's pose now stands for the rest shape: the reference of later moves.
        poses.record_reference(obj, handle)
        settings.active_handle_index = len(settings.handles) - 1
        note = " (Bind again to use it)" if settings.is_bound else ""
        return f"Handle '{group.name}' with {len(indices)} vertices{note}"


def _assign_selected(context, obj, group):
    """Assign the Edit-Mode selection to `group` at weight 1, from Edit Mode.

    Blender's own Assign writes the edit mesh's deform layer in one call;
    ``VertexGroup.add`` would need Object Mode.
    """
    tool_settings = context.scene.tool_settings
    weight = tool_settings.vertex_group_weight
    obj.vertex_groups.active_index = group.index
    tool_settings.vertex_group_weight = 1.0
    try:
        bpy.ops.object.vertex_group_assign()
    finally:
        tool_settings.vertex_group_weight = weight


def _display_size(obj, mesh):
    # A tenth of the mesh's largest extent, so the Empty is visible but not in the way.
    extent = np.ptp(mesh_io.read_positions(mesh), axis=0).max() if len(mesh.vertices) else 1.0
    return float(max(extent * 0.1 * max(obj.scale), 1e-3))


class LAPLACE_OT_remove_handle(_ObjectOperator, bpy.types.Operator):
    """Remove the active handle from the list (its vertex group and Empty stay)"""

    bl_idname = "laplace.remove_handle"
    bl_label = "Remove Handle"

    @classmethod
    def poll(cls, context):
        obj = _active_mesh(context)
        return obj is not None and len(obj.laplace_deform.handles) > 0

    def run(self, _context, obj):
        settings = obj.laplace_deform
        index = min(settings.active_handle_index, len(settings.handles) - 1)
        name = settings.handles[index].vertex_group
        settings.handles.remove(index)
        settings.active_handle_index = max(0, index - 1)
        note = " (Bind again)" if settings.is_bound else ""
        return f"Removed handle '{name}'{note}"


class LAPLACE_OT_bind(_ObjectOperator, bpy.types.Operator):
    """Factor the deformation system once; then moving the Empties deforms the mesh"""

    bl_idname = "laplace.bind"
    bl_label = "Bind"

    def run(self, context, obj):
        window_manager = context.window_manager
        window_manager.progress_begin(0.0, 1.0)
        try:
            info = api.bind(obj, progress=window_manager.progress_update)
        finally:
            window_manager.progress_end()
        overlap = (
            f", {info['overlap']} anchor vertices taken over by handles" if info["overlap"] else ""
        )
        solver = ", ".join(name for name in (info["backend"], info["lse_solver"]) if name)
        mirrored = (
            f", mirrored across {info['symmetry']} (largest gap {info['mirror_gap']:.1e} of the "
            f"diagonal, tolerance {obj.laplace_deform.symmetry_tolerance:g})"
            if info["symmetry"]
            else ""
        )
        # Bound, but the Empties' current poses did not solve, or a drag will run the
        # full iterations for want of memory for the reduced model.
        if info["status"]:
            self.report({"WARNING"}, info["status"])
        return (
            f"Bound '{obj.name}': {info['unknowns']} unknowns, {info['handles']} handle(s) "
            f"in {info['bind_seconds']:.3f} s ({solver}){overlap}{mirrored}"
        )


class LAPLACE_OT_unbind(_ObjectOperator, bpy.types.Operator):
    """Restore the rest shape and free the binding"""

    bl_idname = "laplace.unbind"
    bl_label = "Unbind"

    def run(self, _context, obj):
        warning = api.unbind(obj)
        if warning:
            self.report({"WARNING"}, warning)
            return None
        return f"Unbound '{obj.name}'"


class LAPLACE_OT_deform(_ObjectOperator, bpy.types.Operator):
    """Deform once from the rest shape: anchors fixed, each handle moved as its Empty moved"""

    bl_idname = "laplace.deform"
    bl_label = "Deform"

    def run(self, _context, obj):
        settings = obj.laplace_deform
        check_writable(obj)  # before the Empties: a linked mesh is the first thing to say
        poses.check_handles(obj)
        poses.check_evaluated(obj)
        deltas, _ = poses.handle_deltas(obj)
        values = setting_values(settings)
        del values["drag_model"]  # Deform converges: there is no drag to model
        info = api.deform_object(
            obj,
            anchors=settings.anchor_group,
            handles={
                handle.vertex_group: delta
                for handle, delta in zip(settings.handles, deltas, strict=True)
            },
            roi=settings.roi_group or None,
            symmetry=settings.symmetry_axis if settings.symmetry else None,
            symmetry_tolerance=settings.symmetry_tolerance,
            **values,
        )
        settings.bind_seconds = info["bind_seconds"]
        settings.solve_seconds = info["solve_seconds"]
        settings.last_iterations = info["iterations"]
        settings.max_residual = info["max_residual"]
        settings.overlap_count = info["overlap"]
        settings.mirror_gap = info["mirror_gap"]
        return (
            f"Deformed '{obj.name}' ({info['method']}): {info['iterations']} iteration(s), "
            f"largest residual {info['max_residual']:.2e}, {info['total_seconds']:.3f} s"
        )


class LAPLACE_OT_reset(_ObjectOperator, bpy.types.Operator):
    """Back to the rest shape, and the handle Empties back to their bind transforms"""

    bl_idname = "laplace.reset"
    bl_label = "Reset"

    def run(self, _context, obj):
        api.reset(obj)
        return f"Reset '{obj.name}' to its rest shape"


class LAPLACE_OT_apply(_ObjectOperator, bpy.types.Operator):
    """Keep the current shape as the new rest shape and drop the binding"""

    bl_idname = "laplace.apply"
    bl_label = "Apply"

    def run(self, _context, obj):
        note = api.apply(obj)
        note = f"; {note}" if note else ""
        return f"Applied: the current shape of '{obj.name}' is its new rest shape{note}"


class LAPLACE_OT_apply_as_shape_key(_ObjectOperator, bpy.types.Operator):
    """Keep the current shape as a new shape key over the rest shape and drop the binding"""

    bl_idname = "laplace.apply_as_shape_key"
    bl_label = "Apply as Shape Key"

    name: bpy.props.StringProperty(
        name="Name", description="Name of the new shape key", default="Laplace Edit"
    )

    def run(self, _context, obj):
        name, note = api.apply_as_shape_key(obj, self.name)
        note = f"; {note}" if note else ""
        return f"Kept the shape of '{obj.name}' as the shape key '{name}'{note}"


class LAPLACE_OT_show_distortion(_ObjectOperator, bpy.types.Operator):
    """Colour the 3D Views by the distortion of the latest solve, or back as they were"""

    bl_idname = "laplace.show_distortion"
    bl_label = "Show Distortion"
    # The viewport's shading is not part of the undo history.
    bl_options = {"REGISTER"}

    def run(self, context, obj):
        try:
            now_shown = distortion.toggle_display(obj, context.screen)
        except ValueError as error:
            raise DeformError(str(error)) from None
        return "Showing the distortion" if now_shown else "Viewport colours restored"


CLASSES = (
    LAPLACE_OT_add_handle,
    LAPLACE_OT_remove_handle,
    LAPLACE_OT_bind,
    LAPLACE_OT_unbind,
    LAPLACE_OT_deform,
    LAPLACE_OT_reset,
    LAPLACE_OT_apply,
    LAPLACE_OT_apply_as_shape_key,
    LAPLACE_OT_show_distortion,
)
