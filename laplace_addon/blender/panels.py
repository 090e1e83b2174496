"""The 3D View sidebar panel (tab "Laplace") and its list of handles.

The panel shows for an active mesh, and for an active Empty (any object) that
drives a handle of a bound mesh: selecting the Empty to drag it must not take
away the solve time, iterations and status the drag is watched by.

At Blender's default sidebar width (220 px at a UI scale of 1) nothing is cut
off: messages are wrapped to the region's width (``wrapped_label``), labels
beside a field (property split) are short, and the ARAP settings have a
sub-panel whose checkbox spans its whole width.
"""

import textwrap

import bpy

from . import distortion, lifecycle, refinement, session

# Pixels per character of the UI font at scale 1, on the wide side of its
# average, and what a panel row spends on margins, an icon and the sidebar's
# strip of tabs, which the region's width includes (Blender 4.3: a label of 39
# characters was cut off in a region 277 px wide, with 40 px for all of them).
CHARACTER_PIXELS = 6.0
ROW_MARGIN_PIXELS = 72.0
# Blender's sidebar width at scale 1, for a region that reports none (a script's context).
SIDEBAR_PIXELS = 220.0


def characters_per_line(context):
    """How many characters of a label fit across the panel in `context`'s region."""
    region = getattr(context, "region", None)
    width = region.width if region is not None and region.width > 0 else SIDEBAR_PIXELS
    # Background Blender has no display and reports a scale of 0.
    scale = context.preferences.system.ui_scale or 1.0
    return max(12, int((width - ROW_MARGIN_PIXELS * scale) / (CHARACTER_PIXELS * scale)))


def wrapped_label(layout, context, text, icon="NONE"):
    """`text` as labels of at most ``characters_per_line`` characters, aligned under the icon."""
    lines = textwrap.wrap(text, characters_per_line(context)) or [""]
    column = layout.column(align=True)
    for number, line in enumerate(lines):
        column.label(text=line, icon=icon if number == 0 or icon == "NONE" else "BLANK1")


def bound_handle_of(context):
    """(mesh object, handle) whose handle the active object drives, or (None, None).

    Looks through the scene's bound mesh objects: a scene holds few, each with
    a few handles, so this costs nothing per redraw.
    """
    active = context.active_object
    if active is None or active.type == "MESH":
        return None, None
    for obj in context.scene.objects:
        if obj.type != "MESH" or not obj.laplace_deform.is_bound:
            continue
        for handle in obj.laplace_deform.handles:
            if handle.empty == active:
                return obj, handle
    return None, None


class LAPLACE_UL_handles(bpy.types.UIList):
    """One row per handle: its vertex group, and whether it has an Empty.

    The active handle's Empty is shown under the list at full width: beside the
    group, half a sidebar cut the names off.
    """

    def draw_item(self, _context, layout, data, item, _icon, _active_data, _active_prop):
        obj = data.id_data
        row = layout.row(align=True)
        row.prop_search(item, "vertex_group", obj, "vertex_groups", text="", icon="GROUP_VERTEX")
        row.label(text="", icon="EMPTY_AXIS" if item.empty is not None else "ERROR")


class _SidebarPanel:
    """Where every Laplace panel lives: the 3D View's sidebar, tab Laplace."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Laplace"


class LAPLACE_PT_deform(_SidebarPanel, bpy.types.Panel):
    bl_label = "Laplacian Deform"
    bl_idname = "LAPLACE_PT_deform"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is not None and obj.type == "MESH":
            return True
        return bound_handle_of(context)[0] is not None

    def draw(self, context):
        obj = context.active_object
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        if obj.type != "MESH":
            _draw_handle(layout, context)
            return
        settings = obj.laplace_deform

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
        if 0 <= settings.active_handle_index < len(settings.handles):
            active = settings.handles[settings.active_handle_index]
            row = layout.row()
            row.use_property_split = False
            row.prop(active, "empty", text="", icon="EMPTY_AXIS")
        if obj.mode != "EDIT":
            wrapped_label(layout, context, "Add handles from an Edit Mode selection", "INFO")

        column = layout.column()
        column.prop(settings, "method")
        column.prop(settings, "weights")
        column.prop(settings, "constraints")
        if settings.constraints == "soft":
            column.prop(settings, "soft_weight")
        output_row = column.row()
        # With shape keys the output is the Laplace key whatever is chosen.
        output_row.active = obj.data.shape_keys is None
        output_row.prop(settings, "output")
        column.prop(settings, "distortion")
        if settings.distortion != "none" or distortion.shown(obj):
            shown = distortion.shown(obj)
            row = layout.row()
            row.operator(
                "laplace.show_distortion",
                text="Hide Distortion" if shown else "Show Distortion",
                icon="COLOR",
                depress=shown,
            )
        column = layout.column()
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
        layout.operator("laplace.apply_as_shape_key", icon="SHAPEKEY_DATA")

        _draw_state(layout, context, obj)


class LAPLACE_PT_arap(_SidebarPanel, bpy.types.Panel):
    """The ARAP settings, for an active mesh whose method is ARAP."""

    bl_label = "ARAP"
    bl_idname = "LAPLACE_PT_arap"
    bl_parent_id = "LAPLACE_PT_deform"

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH" and obj.laplace_deform.method == "arap"

    def draw(self, context):
        settings = context.active_object.laplace_deform
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        column = layout.column()
        column.prop(settings, "iterations")
        column.prop(settings, "tolerance")
        drag = column.row()
        drag.active = settings.constraints == "hard"
        # A menu, as Method's: three buttons would cut Reduced short at the default width.
        drag.prop(settings, "drag_model")
        chosen = _drag_model_note(context.active_object)
        if chosen:
            note = column.row()
            note.alignment = "RIGHT"
            note.label(text=chosen)
        # A checkbox across the whole width: its label would not fit beside it.
        # Uniform weights are never negative: shown, but inactive.
        weights_row = layout.row()
        weights_row.use_property_split = False
        weights_row.active = settings.weights == "cotangent"
        weights_row.prop(settings, "keep_negative_weights")


class LAPLACE_PT_symmetry(_SidebarPanel, bpy.types.Panel):
    """Mirror symmetry, switched on in the header, for an active mesh."""

    bl_label = "Symmetry"
    bl_idname = "LAPLACE_PT_symmetry"
    bl_parent_id = "LAPLACE_PT_deform"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH"

    def draw_header(self, context):
        self.layout.prop(context.active_object.laplace_deform, "symmetry", text="")

    def draw(self, context):
        settings = context.active_object.laplace_deform
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        column = layout.column()
        column.active = settings.symmetry
        column.row().prop(settings, "symmetry_axis", expand=True)
        column.prop(settings, "symmetry_tolerance")
        if settings.is_bound and settings.symmetry:
            gap = f"Largest gap at Bind: {settings.mirror_gap:.1e} of the diagonal"
            wrapped_label(layout, context, gap, "MOD_MIRROR")


def _draw_handle(layout, context):
    """The active Empty's view: which mesh and handle it drives, and the live figures."""
    obj, handle = bound_handle_of(context)
    wrapped_label(layout, context, f"Mesh: {obj.name}", "OUTLINER_OB_MESH")
    wrapped_label(layout, context, f"Handle: {handle.vertex_group}", "GROUP_VERTEX")
    layout.prop(obj.laplace_deform, "live")
    _draw_state(layout, context, obj)


def _drag_model_note(obj):
    """What drags run for `obj`'s binding where the setting does not say it, or "".

    The model "auto" chose by the size, or Full where the reduced model found no
    memory at Bind (chosen by "auto" or named).
    """
    settings, binding = obj.laplace_deform, session.lookup_any(obj)
    if binding is None or not binding.deformer.stats.drag_model:
        return ""
    stats = binding.deformer.stats
    items = settings.bl_rna.properties["drag_model"].enum_items
    if stats.subspace_out_of_memory:
        return f"{items['iterations'].name}: no memory for {items['subspace'].name}"
    if settings.drag_model != "auto":
        return ""
    return f"Auto: {items[stats.drag_model].name} at this size"


def _draw_state(layout, context, obj):
    """The box of what the binding did: bound or not, the figures, the status."""
    settings = obj.laplace_deform
    box = layout.box()
    stats = box.column(align=True)
    stats.label(text="Bound" if settings.is_bound else "Not bound")
    if settings.overlap_count:
        wrapped_label(
            stats,
            context,
            f"{settings.overlap_count} anchor vertices are handles (handle wins)",
            "INFO",
        )
    # Unbind clears the figures; a Deform without binding shows its own.
    if settings.is_bound or settings.solve_seconds:
        _draw_figures(stats, settings)
    if lifecycle.options_changed(obj):
        wrapped_label(
            box, context, "Solver settings changed: they apply at the next update", "INFO"
        )
    if settings.status:
        wrapped_label(box, context, settings.status, "INFO" if settings.status_is_note else "ERROR")
    if refinement.label(obj):  # a drag's shape being converged, or converged
        wrapped_label(box, context, refinement.label(obj), "INFO")


def _draw_figures(stats, settings):
    stats.label(text=f"Bind: {settings.bind_seconds * 1000:.1f} ms")
    stats.label(text=f"Solve: {settings.solve_seconds * 1000:.1f} ms")
    stats.label(text=f"Iterations: {settings.last_iterations}")
    stats.label(text=f"Largest residual: {settings.max_residual:.2e}")


CLASSES = (LAPLACE_UL_handles, LAPLACE_PT_deform, LAPLACE_PT_arap, LAPLACE_PT_symmetry)
