"""One handle update of this project end to end through Blender (imports ``bpy``).

What a user's drag costs, through the extension itself: the add-on registered,
the mesh set up as a user would (``obj.laplace_deform``: anchor group, one
handle on an Empty at the handle's centroid, the method), bound with
``bpy.ops.laplace.bind``. The timed update is

    Empty's world matrix set → ``view_layer.update()``: the depsgraph_update_post
    handler sees the moved Empty, solves and writes the positions into the mesh
    → ``view_layer.update()`` again: the written mesh evaluated, as the next
    viewport redraw would (the handler finds nothing moved and returns).

So it ends with the new shape ready to draw, like the modifier's re-evaluation.

A *drag* is ``DRAG_MOVES`` such moves in a row, from the rest pose to the
case's motion, each followed by one ``view_layer.update()``, then the written
mesh evaluated: *synchronous* as the ``bpy`` module runs (every update solves),
or *coalesced* along the add-on's interactive path for a slow object, forced
here (``coalescing_forced``): the updates only mark the object pending, then
the timer's callback ``scheduler.solve_pending`` runs once, as Blender would
between two redraws, and solves at the last pose.
"""

import contextlib
import math
import os
import sys

import bpy
import numpy as np

from laplace_addon.blender import mesh_io, refinement, scheduler, session

from . import scene

HANDLER_PATH = "depsgraph handler (bpy.ops.laplace.bind, Empty moved, view_layer.update)"
DRAG_MOVES = 5
# ``arap``'s timed update is one step of a drag this many steps long, its last,
# warm from the interactive shape solved (cold) at the pose before it: a drag's
# steps are small and warm.
ARAP_DRAG_STEPS = 24


@contextlib.contextmanager
def coalescing_forced():
    """The add-on as in interactive Blender with every solve slower than a frame.

    The ``bpy`` module runs in background mode, where the add-on never defers
    a solve (timers never fire there).
    """
    saved = scheduler.interactive, scheduler.FRAME_BUDGET_SECONDS
    scheduler.interactive = lambda: True
    scheduler.FRAME_BUDGET_SECONDS = -math.inf  # even an unmeasured object is slow
    try:
        yield
    finally:
        scheduler.interactive, scheduler.FRAME_BUDGET_SECONDS = saved


@contextlib.contextmanager
def dragged_in_a_window():
    """The add-on as a drag in interactive Blender runs it: the interactive shape, in the handler.

    The ``bpy`` module runs in background mode, where every live solve is
    converged (nothing would refine it later); a window's drag takes
    ``arap``'s interactive shape, and is measured here without coalescing (every
    update solves, as one under a frame would).
    """
    saved = scheduler.interactive, scheduler.FRAME_BUDGET_SECONDS
    scheduler.interactive = lambda: True
    scheduler.FRAME_BUDGET_SECONDS = math.inf
    try:
        yield
    finally:
        scheduler.interactive, scheduler.FRAME_BUDGET_SECONDS = saved
        refinement.reset()


@contextlib.contextmanager
def quiet_stdout():
    """Silence file descriptor 1: Blender prints operator reports ("Info: Bound …") there."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class LiveUpdate:
    """A mesh object bound by the extension for `method` on `case`, in the current scene.

    The add-on must be registered (``laplace_addon.register()``).
    """

    def __init__(self, case, method):
        """`method` is the engine's, or "subspace": arap with the reduced drag model."""
        self.case = case
        self.method = method
        self.drags_interactively = method in ("arap", "subspace")
        self.mode = HANDLER_PATH
        self.obj = scene.mesh_object(f"mesh-{method}", case.vertices, case.triangles)
        mesh_io.set_vertex_group(self.obj, "fixed", case.fixed)
        mesh_io.set_vertex_group(self.obj, "handle", case.handle)
        self.empty = scene.empty_object(f"handle-{method}")
        # The handle turns about its Empty: put it at the handle's centroid, so
        # moving the Empty by the case's motion moves the handle by it.
        rest = np.eye(4)
        rest[:3, 3] = case.vertices[case.handle].mean(axis=0)
        self.rest_matrix = scene.matrix(rest)
        self.motion = scene.matrix(case.motion @ rest)
        # Evenly spaced poses on the way (Matrix.lerp interpolates rotations), ending at the motion.
        self.drag_poses = [
            self.rest_matrix.lerp(self.motion, step / DRAG_MOVES)
            for step in range(1, DRAG_MOVES + 1)
        ]
        self.empty.matrix_world = self.rest_matrix
        settings = self.obj.laplace_deform
        settings.anchor_group = "fixed"
        settings.method = "arap" if method == "subspace" else method
        settings.drag_model = "subspace" if method == "subspace" else "iterations"
        handle = settings.handles.add()
        handle.vertex_group = "handle"
        handle.empty = self.empty
        bpy.context.view_layer.update()
        with (
            quiet_stdout(),
            bpy.context.temp_override(
                object=self.obj, active_object=self.obj, selected_objects=[self.obj]
            ),
        ):
            if bpy.ops.laplace.bind() != {"FINISHED"}:
                raise RuntimeError(f"bpy.ops.laplace.bind did not finish for {method}")

    def reset(self):
        """Empty back at rest and the mesh with it (untimed); for ``arap``, then at the
        drag's last pose but one, solved as the drag solves it."""
        self.empty.matrix_world = self.rest_matrix
        bpy.context.view_layer.update()
        bpy.context.view_layer.update()
        if self.drags_interactively:
            with dragged_in_a_window():
                self.empty.matrix_world = self.rest_matrix.lerp(
                    self.motion, (ARAP_DRAG_STEPS - 1) / ARAP_DRAG_STEPS
                )
                bpy.context.view_layer.update()
                bpy.context.view_layer.update()

    def park(self):
        """Empty back at rest, the mesh with it, as a window's drag ends there (untimed).

        For a drag's shape left shown while another object is measured: outside
        a window the handler would converge it at the next update of the scene.
        """
        with dragged_in_a_window():
            self.empty.matrix_world = self.rest_matrix
            bpy.context.view_layer.update()
            bpy.context.view_layer.update()

    def move(self):
        """The timed update; see the module docstring. ``arap``'s is a window's drag step."""
        window = dragged_in_a_window() if self.drags_interactively else contextlib.nullcontext()
        with window:
            self.empty.matrix_world = self.motion
            bpy.context.view_layer.update()
            bpy.context.view_layer.update()

    def drag(self, coalesced):
        """A timed drag, synchronous or coalesced; see the module docstring."""
        with coalescing_forced() if coalesced else contextlib.nullcontext():
            for pose in self.drag_poses:
                self.empty.matrix_world = pose
                bpy.context.view_layer.update()
            if coalesced:
                scheduler.solve_pending()
        bpy.context.view_layer.update()

    def _binding(self):
        return session.lookup(self.obj, mesh_io.topology_signature(self.obj.data))

    def solve_count(self):
        """How many times the engine has solved for this object's binding."""
        return self._binding().deformer.stats.deform_calls

    def check_drag(self, expected, coalesced):
        """A drag's solve count, and that it ends with `expected` in the mesh."""
        self.reset()
        before = self.solve_count()
        self.drag(coalesced)
        return {
            "moves": DRAG_MOVES,
            "solves": self.solve_count() - before,
            **self._compare(expected),
        }

    def check(self, expected):
        """That an update puts `expected` (the engine's (n, 3) solution) in the mesh.

        For ``arap``, whose drag update is interactive, `expected` is the converged
        shape, and the comparison is its distance from it (``from_converged``);
        None leaves the comparison out.
        """
        self.reset()
        self.move()
        compared = self._compare(expected)
        if self.drags_interactively:
            if "mesh_vs_engine" in compared:
                compared["from_converged"] = compared.pop("mesh_vs_engine")
            compared["result"] = self._binding().deformer.stats.result
        return {"mode": self.mode, **compared}

    def _compare(self, expected):
        positions = scene.evaluated_positions(self.obj)
        case = self.case
        handle_miss = np.linalg.norm(positions[case.handle] - case.targets, axis=1).max()
        fixed_miss = np.linalg.norm(positions[case.fixed] - case.vertices[case.fixed], axis=1).max()
        compared = {
            "largest_displacement": float(
                np.linalg.norm(positions - case.vertices, axis=1).max() / case.scale
            ),
            "constraint_miss": float(max(handle_miss, fixed_miss) / case.scale),
        }
        if expected is not None:
            # The mesh stores float32: agreement with the engine is to single precision.
            compared["mesh_vs_engine"] = float(np.abs(positions - expected).max() / case.scale)
        return compared
