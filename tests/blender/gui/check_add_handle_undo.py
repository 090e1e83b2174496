"""GUI check, in a real Blender with the extension installed: Undo right after Add Handle.

Not collected by pytest (``check_*``). Blender 4.3 crashed on this undo (4 runs of 4) while
Add Handle left Edit Mode, created the Empty and entered Edit Mode again. Run it from the
worktree, four times, with the extension zip installed (see ``run_check_add_handle_undo.sh``):

    real-blender gui blender --factory-startup --python tests/blender/gui/check_add_handle_undo.py

It adds a handle from an Edit-Mode selection, then calls ``bpy.ops.ed.undo()`` from a
timer (key presses cannot be delivered under Xvfb), prints one ``LAPLACE-CHECK`` line
with what undo left, and quits with status 0; a crash ends Blender with a signal instead.
"""

import sys

import addon_utils
import bpy

MODULE = "bl_ext.user_default.laplace_deform"


def view3d_context():
    window = bpy.context.window_manager.windows[0]
    area = next(area for area in window.screen.areas if area.type == "VIEW_3D")
    region = next(region for region in area.regions if region.type == "WINDOW")
    return {"window": window, "area": area, "region": region}


def set_up():
    addon_utils.enable(MODULE, default_set=True)
    with bpy.context.temp_override(**view3d_context()):
        bpy.ops.object.select_all(action="SELECT")
        bpy.ops.object.delete()
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=10, y_subdivisions=10, size=2.0)
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="DESELECT")
        bpy.ops.object.mode_set(mode="OBJECT")
        obj = bpy.context.object
        for vertex in obj.data.vertices:  # a 121-vertex grid: a loop is fine here
            vertex.select = vertex.co.x > 0.9
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.ed.undo_push(message="selection")
    bpy.app.timers.register(add_handle, first_interval=0.5)


def add_handle():
    with bpy.context.temp_override(**view3d_context()):
        result = bpy.ops.laplace.add_handle()
        print(f"LAPLACE-CHECK add_handle {result}", flush=True)
    bpy.app.timers.register(undo, first_interval=0.5)


def undo():
    with bpy.context.temp_override(**view3d_context()):
        bpy.ops.ed.undo()
    bpy.app.timers.register(report, first_interval=0.5)


def report():
    obj = bpy.data.objects["Grid"]
    empties = [other.name for other in bpy.data.objects if other.type == "EMPTY"]
    print(
        f"LAPLACE-CHECK undo survived: mode={obj.mode} handles={len(obj.laplace_deform.handles)} "
        f"groups={[group.name for group in obj.vertex_groups]} empties={empties}",
        flush=True,
    )
    sys.stdout.flush()
    bpy.ops.wm.quit_blender()


bpy.app.timers.register(set_up, first_interval=0.5)
