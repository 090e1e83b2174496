"""GUI check, in a real Blender with the extension installed: Undo right after Add Handle.

Not collected by pytest (``check_*``). Blender 4.3 crashed on this undo (4 runs of 4) while
Add Handle left Edit Mode, created the Empty and entered Edit Mode again. Run it from the
worktree, four times, with the extension zip installed: ``RUNS=4 tests/blender/gui/run_check.sh
check_add_handle_undo "undo survived"`` does all of it, or by hand:

    real-blender gui blender --factory-startup --python tests/blender/gui/check_add_handle_undo.py

It adds a handle from an Edit-Mode selection, then calls ``bpy.ops.ed.undo()`` from a
timer (key presses cannot be delivered under Xvfb), prints one ``LAPLACE-CHECK`` line
with what undo left, and quits with status 0; a crash ends Blender with a signal instead.
"""

import pathlib
import sys

import addon_utils
import bmesh
import bpy

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from timer_steps import step  # this folder, put on the path just above

MODULE = "bl_ext.user_default.laplace_deform"
SCENE = "/tmp/laplace-undo-check.blend"


def view3d_context():
    window = bpy.context.window_manager.windows[0]
    area = next(area for area in window.screen.areas if area.type == "VIEW_3D")
    region = next(region for region in area.regions if region.type == "WINDOW")
    return {"window": window, "area": area, "region": region}


def later(function):
    bpy.app.timers.register(step(function), first_interval=0.5, persistent=True)


def set_up():
    """A grid with its x > 0.9 column selected, saved and opened: the undo history's start."""
    addon_utils.enable(MODULE, default_set=True)
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    mesh = bpy.data.meshes.new("Grid")
    grid = bmesh.new()
    bmesh.ops.create_grid(grid, x_segments=10, y_segments=10, size=1.0)
    for vertex in grid.verts:  # 100 vertices: a loop is fine in a check script
        vertex.select = vertex.co.x > 0.9
    grid.to_mesh(mesh)
    grid.free()
    obj = bpy.data.objects.new("Grid", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.wm.save_as_mainfile(filepath=SCENE)
    later(enter_edit_mode)
    bpy.ops.wm.open_mainfile(filepath=SCENE)


def enter_edit_mode():
    with bpy.context.temp_override(**view3d_context()):
        # "EXEC_DEFAULT", True: push an undo step, as a click does (scripts' calls do not).
        bpy.ops.object.mode_set("EXEC_DEFAULT", True, mode="EDIT")
        # A selection made in Edit Mode, as a user's: an edit-mesh undo step before Add Handle.
        bpy.ops.mesh.select_all("EXEC_DEFAULT", True, action="SELECT")
    later(add_handle)


def add_handle():
    with bpy.context.temp_override(**view3d_context()):
        result = bpy.ops.laplace.add_handle("EXEC_DEFAULT", True)
    print(f"LAPLACE-CHECK add_handle {result}: {state()}", flush=True)
    later(undo)


def undo():
    with bpy.context.temp_override(**view3d_context()):
        bpy.ops.ed.undo()
    print(f"LAPLACE-CHECK first undo survived: {state()}", flush=True)
    later(undo_again)


def undo_again():
    with bpy.context.temp_override(**view3d_context()):
        bpy.ops.ed.undo()
    later(report)


def state():
    obj = bpy.data.objects["Grid"]
    empties = [other.name for other in bpy.data.objects if other.type == "EMPTY"]
    return (
        f"mode={obj.mode} handles={len(obj.laplace_deform.handles)} "
        f"groups={[group.name for group in obj.vertex_groups]} empties={empties}"
    )


def report():
    print(f"LAPLACE-CHECK undo survived: {state()}", flush=True)
    bpy.ops.wm.quit_blender()


later(set_up)
