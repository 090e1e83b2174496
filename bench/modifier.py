"""Blender's built-in Laplacian Deform modifier as a peer, driven through ``bpy``.

Set-up, as a user would build it: a vertex group "anchors" = fixed ∪ handle
for the modifier (Repeat = 1), a Hook modifier before it that moves the group
"handle" with an Empty. The Hook's inverse matrix is the identity and the Empty
starts at the identity, so setting the Empty's world matrix to the case's motion
moves the handle exactly by it.

- ``bind``: ``object.laplaciandeform_bind`` (which evaluates the modifier to
  build and factor its system) and the depsgraph update after it.
- ``update``: the Empty moved, then one depsgraph evaluation (Hook + solve).

Its anchors are soft, so the handle misses its target; ``facts`` reports by how
much, relative to the case's scale.
"""

import bpy
import numpy as np

from . import scene


class BlenderModifier:
    """Blender's Laplacian Deform on one case; phases ``bind`` and ``update``."""

    name = "blender"
    phases = ("bind", "update")

    def __init__(self, case):
        self.case = case
        scene.empty_scene()
        self.obj = scene.mesh_object("tube", case.vertices, case.triangles)
        scene.vertex_group(self.obj, "anchors", np.concatenate([case.fixed, case.handle]))
        scene.vertex_group(self.obj, "handle", case.handle)
        self.empty = scene.empty_object("handle")
        hook = self.obj.modifiers.new("Hook", "HOOK")
        hook.object = self.empty
        hook.vertex_group = "handle"
        self.modifier = None
        self._new_modifier()
        self.rest_matrix = scene.matrix(np.eye(4))
        self.motion = scene.matrix(case.motion)
        bpy.context.view_layer.update()

    def _new_modifier(self):
        # A fresh, unbound modifier after the Hook. Unbinding instead (the bind
        # operator toggles) corrupts the heap in bpy 5.0.1 and aborts the process.
        if self.modifier is not None:
            self.obj.modifiers.remove(self.modifier)
        self.modifier = self.obj.modifiers.new("LD", "LAPLACIANDEFORM")
        self.modifier.vertex_group = "anchors"
        self.modifier.iterations = 1
        bpy.context.view_layer.update()

    def _bind(self):
        with bpy.context.temp_override(object=self.obj, active_object=self.obj):
            bpy.ops.object.laplaciandeform_bind(modifier=self.modifier.name)
        bpy.context.view_layer.update()

    def _at_rest(self):
        self.empty.matrix_world = self.rest_matrix
        bpy.context.view_layer.update()

    def setup(self, phase):
        if phase == "update" and not self.modifier.is_bind:
            self._at_rest()
            self._bind()
            if not self.modifier.is_bind:
                raise RuntimeError("Blender's Laplacian Deform modifier did not bind")

    def prepare(self, phase):
        self._at_rest()
        if phase == "bind" and self.modifier.is_bind:
            self._new_modifier()

    def run(self, phase):
        if phase == "bind":
            self._bind()
        else:
            self.empty.matrix_world = self.motion
            bpy.context.view_layer.update()

    def close(self):
        pass

    def facts(self, converged=True):
        """Whether it bound and deformed, and how far the handle and anchors miss.

        `converged` is the systems' common signature (``Project.facts``); nothing
        here needs a converged solve.
        """
        if not self.modifier.is_bind:
            return {"bound": False}
        self.empty.matrix_world = self.motion
        bpy.context.view_layer.update()
        positions = scene.evaluated_positions(self.obj)
        case = self.case
        handle_miss = np.linalg.norm(positions[case.handle] - case.targets, axis=1).max()
        fixed_miss = np.linalg.norm(positions[case.fixed] - case.vertices[case.fixed], axis=1).max()
        moved = np.linalg.norm(positions - case.vertices, axis=1).max()
        free = np.ones(len(case.vertices), dtype=bool)
        free[case.fixed] = free[case.handle] = False
        # When its solve fails ("The system did not find a solution") the modifier
        # passes the Hook's output through: only the handle moves.
        solved = bool(np.abs(positions[free] - case.vertices[free]).max() > 0)
        return {
            "bound": True,
            "solved": solved,
            "largest_displacement": float(moved / case.scale),
            "constraint_miss": float(max(handle_miss, fixed_miss) / case.scale),
            "handle_miss": float(handle_miss / case.scale),
            "fixed_miss": float(fixed_miss / case.scale),
        }
