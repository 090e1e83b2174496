"""GUI check, in a real Blender with the extension installed: a drag's refinement in view.

Not collected by pytest (``check_*``). Run it from the worktree with the extension zip
installed: ``tests/blender/gui/run_check.sh check_refinement_preview "label 'Converged'"`` does
all of it, or by hand:

    real-blender gui blender --python tests/blender/gui/check_refinement_preview.py

It binds a 20,000-vertex ARAP tube (bottom ring anchored, top ring a handle on an Empty),
drags the Empty in twelve timer steps as a mouse drag would move it, then watches the panel's
label and the mesh every 0.1 s until the label reads "Converged": it prints one
``LAPLACE-CHECK`` line with how many shapes the mesh showed while "Refining…", when the label
turned, and the refined shape's distance from a cold converged solve of the same pose (as a
frame change solves one), and how long of that the refinement spent solving; it takes
screenshots to /tmp (``import -window root``) mid-refinement and after, and quits with status
0. It tags
only the sidebars for redraw, as the panel's label does: a viewport redraw takes ~0.2 s
under Xvfb's software renderer, so watching with them slowed what it watched. Blender 4.3.2,
2026-12-22: 25 shapes shown over 18 s, the refined shape 4e-6 of the diagonal from the cold
one. 2026-12-25, ``-- auto`` (the reduced model), the previews spaced by their cost:
"Converged" after 7 s, 2.1 s of it solving, 2 shapes shown (24 s, 31 shapes, at one every
0.25 s).

``-- auto`` drags as a new user does (the default: on this tube the reduced model, which the
line names). ``-- subspace`` after the script (``run_check.sh check_refinement_preview "label
'Converged'" subspace``) drags with the reduced model (the ARAP panel's Drag: Reduced) instead;
the line also gives the median of the drag's solve times (the panel's). Blender 4.3.2,
2026-12-22, reduced: "Converged" after 35 s, 35 shapes shown, the refined shape exactly the
cold one (it starts cold; from the drag's shape it had landed 6.6e-2 of the diagonal away,
after 83 s).
"""

import importlib
import math
import pathlib
import subprocess
import sys
import time

import bpy
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from timer_steps import MODULE, bound_tube, positions, step  # this folder, on the path above

ARGUMENTS = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
DRAG_MODEL = ARGUMENTS[0] if ARGUMENTS else "iterations"
# A second argument, RINGSxSEGMENTS, sizes the tube (timer_steps.py: 100x200); the watch
# waits for "Converged" 120 s per 20,000 vertices.
RINGS, SEGMENTS = map(int, ARGUMENTS[1].split("x")) if len(ARGUMENTS) > 1 else (100, 200)
PATIENCE = 120.0 * max(1.0, RINGS * SEGMENTS / 20_000)
DRAG_STEPS = 12


class Check:
    def __init__(self):
        self.obj, self.empty, self.refinement = bound_tube(DRAG_MODEL, RINGS, SEGMENTS)
        self.steps = 0
        self.solve_seconds = []
        self.shown = []
        self.stopped = None
        self.shot_mid = False
        self.solving = None  # the running core.refinement.Refinement, once seen

    def drag(self):
        """One step of the drag: the Empty turned and moved a twelfth of the way."""
        if self.steps:
            stats = self.obj.laplace_deform
            self.solve_seconds.append(stats.solve_seconds)
        self.steps += 1
        share = self.steps / DRAG_STEPS
        self.empty.rotation_euler = (0.0, math.radians(90.0) * share, 0.0)
        self.empty.location = (2.5 * share, 0.0, 4.0 - 1.5 * share)
        if self.steps < DRAG_STEPS:
            return 0.05
        self.stopped = time.perf_counter()
        self.shown = [positions(self.obj)]
        bpy.app.timers.register(step(self.watch), first_interval=0.1)
        return None

    def watch(self):
        label = self.refinement.label(self.obj)
        now = positions(self.obj)
        elapsed = time.perf_counter() - self.stopped
        if label == "" and elapsed < 10.0:  # the drag's last solve still deferred to a timer
            self.shown = [now]
            return 0.1
        if label == self.refinement.REFINING:
            entry = self.refinement._running.get(self.obj.session_uid)
            self.solving = entry.refinement if entry is not None else self.solving
            if not np.array_equal(now, self.shown[-1]):
                self.shown.append(now)
            redraw()
            if len(self.shown) >= 2 and not self.shot_mid:
                subprocess.run(["import", "-window", "root", "/tmp/laplace-refining.png"])
                self.shot_mid = True
            if elapsed < PATIENCE:
                return 0.1
        refined = now
        # What the drag ran ("auto" resolved), as the ARAP panel says it.
        session = importlib.import_module(MODULE + ".laplace_addon.blender.session")
        binding = session.lookup_any(self.obj)
        self.chosen = binding.deformer.stats.drag_model
        subprocess.run(["import", "-window", "root", "/tmp/laplace-converged.png"])
        # A frame change keeps a refined shape (it is the cold solve already): the
        # cold converged solve of the same pose, forced, as a frame change solves it.
        lifecycle = importlib.import_module(MODULE + ".laplace_addon.blender.lifecycle")
        lifecycle.solve_live(self.obj, force=True, warm_start=False)
        cold = positions(self.obj)
        size = np.linalg.norm(refined.max(axis=0) - refined.min(axis=0))
        previews = len(self.shown) - 1
        print(
            f"LAPLACE-CHECK label {label!r} after {elapsed:.1f} s; {previews} shapes shown "
            f"while refining; refined vs cold converged {np.abs(refined - cold).max() / size:.1e} "
            f"of the diagonal; drag's shape vs refined "
            f"{np.abs(self.shown[0] - refined).max() / size:.1e}; drag model {DRAG_MODEL} "
            f"({self.chosen}), "
            f"median step solve {1000 * np.median(self.solve_seconds):.1f} ms; the refinement "
            f"solved for {self.solving.seconds if self.solving else 0.0:.1f} s of them",
            flush=True,
        )
        bpy.ops.wm.quit_blender()
        return None


def redraw():
    """The sidebars, for the screenshots' label: not the viewports, whose redraws under a
    software renderer take ~0.2 s each and would slow the refinement they watch."""
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            for region in area.regions:
                if region.type == "UI":
                    region.tag_redraw()


def start():
    subprocess.run(["xdotool", "key", "Escape"])  # the splash screen, over the viewport
    check = Check()
    bpy.app.timers.register(step(check.drag), first_interval=0.5)


bpy.app.timers.register(step(start), first_interval=1.0)
