"""The 3D View sidebar panel (tab "Laplace") and its list of handles."""

import bpy

from . import lifecycle


class LAPLACE_UL_handles(bpy.types.UIList):
    """One row per handle: its vertex group and its Empty."""

    def draw_item(self, _context, layout, data, item, _icon, _active_data, _active_prop):
        obj = data.id_data
        row = layout.row(align=True)
        row.prop_search(item, "vertex_group", obj, "vertex_groups", text="", icon="GROUP_VERTEX")
        row.prop(item, "empty", text="", icon="EMPTY_AXIS")


class LAPLACE_PT_deform(bpy.types.Panel):
    bl_label = "Laplacian Deform"
    bl_idname = "LAPLACE_PT_deform"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Laplace"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH"

    def draw(self, context):
        obj = context.active_object
        settings = obj.laplace_deform
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False

        column = layout.column()
        column.prop_search(settings, "anchor_group", obj, "vertex_groups", icon="GROUP_VERTEX")
        column.prop_search(settings, "roi_group", obj, "vertex_groups", icon="GROUP_VERTEX")

        layout.label(text="Handles")
        row = layout.row()
        row.template_list(
            "LAPLACE_UL_handles", "", settings, "handles", settings, "active_handle_index", rows=3
        )
        buttons = row.column(align=True)
        buttons.operator("laplace.add_handle", icon="ADD", text="")
        buttons.operator("laplace.remove_handle", icon="REMOVE", text="")
        if obj.mode != "EDIT":
            layout.label(text="Add handles from an Edit Mode selection", icon="INFO")

        column = layout.column()
        column.prop(settings, "method")
        column.prop(settings, "weights")
        column.prop(settings, "constraints")
        if settings.constraints == "soft":
            column.prop(settings, "soft_weight")
        if settings.method == "arap":
            column.prop(settings, "iterations")
            column.prop(settings, "tolerance")
            # Uniform weights are never negative: shown, but inactive.
            weights_row = column.row()
            weights_row.active = settings.weights == "cotangent"
            weights_row.prop(settings, "keep_negative_weights")
        column.prop(settings, "live")

        row = layout.row(align=True)
        if settings.is_bound:
            row.operator("laplace.unbind", icon="UNLINKED")
        else:
            row.operator("laplace.bind", icon="LINKED")
        row.operator("laplace.deform", icon="MOD_MESHDEFORM")
        row = layout.row(align=True)
        row.operator("laplace.reset", icon="LOOP_BACK")
        row.operator("laplace.apply", icon="CHECKMARK")

        box = layout.box()
        stats = box.column(align=True)
        stats.label(text="Bound" if settings.is_bound else "Not bound")
        if settings.overlap_count:
            stats.label(
                text=f"{settings.overlap_count} anchor vertices are handles (handle wins)",
                icon="INFO",
            )
        stats.label(text=f"Bind: {settings.bind_seconds * 1000:.1f} ms")
        stats.label(text=f"Solve: {settings.solve_seconds * 1000:.1f} ms")
        stats.label(text=f"Iterations: {settings.last_iterations}")
        stats.label(text=f"Largest residual: {settings.max_residual:.2e}")
        if lifecycle.options_changed(obj):
            box.label(text="Solver settings changed: they apply at the next update", icon="INFO")
        if settings.status:
            box.label(text=settings.status, icon="INFO" if settings.status_is_note else "ERROR")


CLASSES = (LAPLACE_UL_handles, LAPLACE_PT_deform)
