"""GUI check, in a real Blender with the extension installed: a grab of the Empty, cancelled.

Not collected by pytest (``check_*``). Run it from the worktree:
``tests/blender/gui/run_check.sh check_grab_cancel "cancelled"`` builds and installs the
extension and runs it under Xvfb.

It binds a 20,000-vertex ARAP tube (bottom ring anchored, top ring a handle on an Empty),
selects the Empty, and grabs it with real input (xdotool: G over the 3D Viewport, the mouse
moved in steps, so that the mesh follows the drag live), then cancels the grab with Escape,
which puts the Empty back at its bind pose, and moves the mouse on (a grab still running
would move the Empty again). It prints one ``LAPLACE-CHECK`` line: how many
interactive shapes the drag showed, whether the mesh is back at its exact rest shape, the
panel's refinement label and status after the handles settled, and whether a traceback
was printed (any fails the check). Blender 4.3.2, 2026-12-24: 5 shapes during the grab, then
the exact rest shape, nothing printed; before that day's fix the cancel raised
"nothing to refine" from the drag's timer. ``-- auto`` or ``-- subspace`` after the script
(``run_check.sh check_grab_cancel "cancelled" auto``) sets the ARAP panel's Drag (default
Full): with Auto the tube, above 15,000 free vertices, drags with the reduced model; the
line names the model the drag ran.
"""

import importlib
import pathlib
import subprocess
import sys

import bpy
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from timer_steps import MODULE, bound_tube, positions, step  # this folder, on the path above

ARGUMENTS = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
DRAG_MODEL = ARGUMENTS[0] if ARGUMENTS else "iterations"
# A point inside the 3D Viewport of the default layout in a 1600 × 1000 window.
VIEWPORT = (600, 400)
MOUSE_STEPS = 10


class Recorded:
    """``sys.stderr`` kept as it is, and what is written to it recorded: Blender prints an
    exception from a handler or timer there, and the check fails on one."""

    def __init__(self, stream):
        self.stream, self.text = stream, []

    def write(self, text):
        self.text.append(text)
        return self.stream.write(text)

    def __getattr__(self, name):
        return getattr(self.stream, name)


def xdotool(*arguments):
    subprocess.run(["xdotool", *map(str, arguments)], check=True)


class Check:
    def __init__(self):
        self.obj, self.empty, self.refinement = bound_tube(DRAG_MODEL)
        self.rest = positions(self.obj)
        self.bind_pose = np.array(self.empty.matrix_world)
        self.obj.select_set(False)
        self.empty.select_set(True)
        bpy.context.view_layer.objects.active = self.empty
        self.moves = 0
        self.shown = []

    def grab(self):
        xdotool("mousemove", *VIEWPORT)
        xdotool("key", "g")
        return 0.2

    def move(self):
        """One mouse step of the grab; the mesh follows in the handler."""
        now = positions(self.obj)
        if not self.shown or not np.array_equal(now, self.shown[-1]):
            self.shown.append(now)
        self.moves += 1
        if self.moves > MOUSE_STEPS:
            xdotool("key", "Escape")
            bpy.app.timers.register(step(self.after_cancel), first_interval=0.3)
            return None
        xdotool("mousemove", VIEWPORT[0] + 25 * self.moves, VIEWPORT[1] - 15 * self.moves)
        return 0.15

    def after_cancel(self):
        """The mouse moved on after Escape: a grab still running would move the Empty."""
        xdotool("mousemove", VIEWPORT[0] - 200, VIEWPORT[1] + 150)
        # Longer than the refinement's settling time, and a few of its slices.
        bpy.app.timers.register(step(self.settled), first_interval=1.5)
        return None

    def settled(self):
        moved_away = len(self.shown) - 1
        back = np.allclose(np.array(self.empty.matrix_world), self.bind_pose, atol=1e-6)
        rest = np.array_equal(positions(self.obj), self.rest)
        label = self.refinement.label(self.obj)
        status = self.obj.laplace_deform.status
        raised = "Traceback" in "".join(sys.stderr.text)
        good = moved_away and back and rest and not label and not status and not raised
        print(
            f"LAPLACE-CHECK {'cancelled' if good else 'failed'}: {moved_away} interactive "
            f"shapes during the grab; Empty back at its bind pose {back}; mesh at its exact "
            f"rest shape {rest}; label {label!r}; status {status!r}; traceback printed {raised}; "
            f"drag model {DRAG_MODEL} ({drag_model_run(self.obj)})",
            flush=True,
        )
        for window in bpy.context.window_manager.windows:
            for area in window.screen.areas:
                area.tag_redraw()
        bpy.app.timers.register(step(screenshot), first_interval=0.5)
        return None


def drag_model_run(obj):
    """What the binding's drags run ("auto" resolved), as the ARAP panel says."""
    session = importlib.import_module(MODULE + ".laplace_addon.blender.session")
    return session.lookup_any(obj).deformer.stats.drag_model


def screenshot():
    subprocess.run(["import", "-window", "root", "/tmp/laplace-grab-cancelled.png"])
    bpy.ops.wm.quit_blender()
    return None


def start():
    xdotool("key", "Escape")  # the splash screen, over the viewport
    check = Check()
    timers = bpy.app.timers
    timers.register(step(check.grab), first_interval=0.5)
    timers.register(step(check.move), first_interval=1.0)


sys.stderr = Recorded(sys.stderr)
bpy.app.timers.register(step(start), first_interval=1.0)
