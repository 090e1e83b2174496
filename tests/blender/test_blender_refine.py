"""A drag's interactive ARAP shape is refined to the converged one once the handles stop.

The ``bpy`` module runs in background mode, where timers never fire and
nothing is refined; these tests make it take the interactive path
(``scheduler.interactive``) and call the timer's callback themselves, on a
fake clock (``refinement.perf_counter``).
"""

import math

import bpy
import numpy as np
import pytest
from mathutils import Euler

import laplace_addon
from laplace_addon.blender import lifecycle, mesh_io, refinement, scheduler
from laplace_addon.core.methods import arap
from laplace_addon.core.refinement import EXPECTED_MARGIN, Refinement

from .test_blender_panel import draw_arap_panel, draw_panel, labels


class FakeClock:
    """Seconds that advance by `tick` at each reading: every piece costs at least one."""

    def __init__(self, tick=0.0):
        self.now = 0.0
        self.tick = tick

    def __call__(self):
        self.now += self.tick
        return self.now


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(refinement, "perf_counter", fake)
    return fake


@pytest.fixture
def interactive(monkeypatch):
    """Blender as with a window, every drag step solved at once in the handler."""
    monkeypatch.setattr(scheduler, "interactive", lambda: True)
    monkeypatch.setattr(scheduler, "FRAME_BUDGET_SECONDS", math.inf)


def positions(obj):
    return mesh_io.read_positions(obj.data)


def stats(obj):
    return lifecycle.current_binding(obj).deformer.stats


def drag(empty, lift):
    empty.location.z += lift
    empty.rotation_euler.y += 0.6
    bpy.context.view_layer.update()


def settle(clock):
    clock.now += refinement.SETTLE_SECONDS


def refine_to_the_end(clock, limit=10_000):
    """Call the timer as Blender would until it ends; the number of calls."""
    for calls in range(1, limit):
        if refinement.refine_pending() is None:
            return calls
    raise AssertionError("the refinement did not end")


def cold_converged(obj):
    """The shape a frame change or a render solves for the pose shown: cold and converged."""
    lifecycle.solve_live(obj, force=True, warm_start=False)
    assert stats(obj).result == "converged"
    return positions(obj)


def test_a_stopped_drag_is_refined_to_the_converged_shape(bound_strip, interactive, clock):
    obj, empty = bound_strip
    drag(empty, 1.0)
    assert stats(obj).result == "interactive"
    shown = positions(obj)
    assert refinement.refining_names() == {obj.name}
    assert bpy.app.timers.is_registered(refinement.refine_pending)
    assert refinement.label(obj) == refinement.REFINING
    assert refinement.REFINING in labels(draw_panel())

    # The handles have not settled yet: nothing runs, the timer waits the rest.
    wait = refinement.refine_pending()
    assert wait == pytest.approx(refinement.SETTLE_SECONDS)
    np.testing.assert_array_equal(positions(obj), shown)

    settle(clock)
    refine_to_the_end(clock)

    refined = positions(obj)
    assert stats(obj).result == "refined" and stats(obj).converged
    assert refinement.label(obj) == refinement.CONVERGED
    assert refinement.CONVERGED in labels(draw_panel())
    assert refinement.REFINING not in labels(draw_panel())
    assert obj.laplace_deform.last_iterations == stats(obj).iterations
    # The update the written mesh causes finds nothing moved: nothing is solved or refined.
    bpy.context.view_layer.update()
    assert stats(obj).result == "refined" and refinement.refining_names() == set()
    # Nor does a frame change: the refinement solved cold, as it would.
    solves = stats(obj).deform_calls
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    assert stats(obj).deform_calls == solves and stats(obj).result == "refined"
    assert refinement.label(obj) == refinement.CONVERGED
    np.testing.assert_array_equal(positions(obj), refined)
    cold = cold_converged(obj)
    np.testing.assert_array_equal(refined, cold)
    assert np.abs(shown - cold).max() > 0


def test_the_shape_is_shown_settling_while_it_refines(bound_strip, interactive, clock):
    obj, empty = bound_strip
    drag(empty, 1.0)
    shown = [positions(obj)]
    settle(clock)
    clock.tick = refinement.SLICE_SECONDS / 4  # a slice runs a few pieces
    while refinement.refine_pending() is not None:
        # What Blender evaluates after the timer returns: a preview's write moves no
        # handle, so nothing is solved and the refinement goes on.
        bpy.context.view_layer.update()
        if refinement.label(obj) == refinement.REFINING:
            assert stats(obj).result == "interactive"
            assert refinement.refining_names() == {obj.name}
            now = positions(obj)
            if not np.array_equal(now, shown[-1]):
                shown.append(now)
    refined = positions(obj)
    assert stats(obj).result == "refined" and refinement.label(obj) == refinement.CONVERGED
    previews = shown[1:-1] if np.array_equal(shown[-1], refined) else shown[1:]
    assert len(previews) >= 2
    # Each preview is of the same solve on its way: nearer the result than the drag's shape.
    farthest = np.abs(shown[0] - refined).max()
    assert all(np.abs(preview - refined).max() < farthest for preview in previews)


@pytest.mark.parametrize(
    ("redraws", "dragged"),
    [([], 0), ([0.5], 0), ([0.2] * 6, 0), ([0.2] * 6, 100)],
    ids=["free", "one", "several", "after-the-drag's"],
)
def test_previews_take_a_bounded_share_of_the_refinement(
    bound_strip, interactive, clock, redraws, dragged
):
    # After each preview Blender's main loop takes the `redraws` seconds on the
    # clock before the timer's next calls (it evaluates and redraws the written
    # mesh, a viewport's anti-aliasing several times): a heavy scene, or none;
    # and 0.2 s before each of the first `dragged` calls, the drag's own redraws.
    obj, empty = bound_strip
    drag(empty, 1.0)
    settle(clock)
    clock.tick = refinement.SLICE_SECONDS / 4
    shown, written_at, pending = [positions(obj)], [], [0.2] * dragged
    start = clock.now
    while refinement.refine_pending() is not None:
        now = positions(obj)
        if not np.array_equal(now, shown[-1]):
            shown.append(now)
            written_at.append(clock.now)
            pending = list(redraws)
        bpy.context.view_layer.update()
        if pending:
            clock.now += pending.pop(0)
    assert stats(obj).result == "refined"
    previews = written_at[:-1]  # the last write is the result
    assert len(previews) >= 2
    # Each preview comes once its interval has passed since the last, at a call:
    # its cost counted against an idle Blender's gap at most (all those before
    # the first preview can be the drag's).
    cost = sum(redraws)
    counted = cost - len(redraws) * refinement._IDLE_GAP
    shortest = max(refinement.PREVIEW_SECONDS, counted / refinement.PREVIEW_SHARE)
    assert np.diff(previews).min() >= shortest - refinement.SLICE_SECONDS
    assert cost * len(previews) <= refinement.PREVIEW_SHARE * (clock.now - start)


def test_a_refinement_spaces_its_first_preview_by_the_last_ones_cost(
    bound_strip, interactive, clock
):
    obj, empty = bound_strip
    redraws = [0.2] * 6  # what Blender takes after each preview (``test_previews_take…``)

    def refine(start):
        shown, written_at, pending = [positions(obj)], [], []
        while refinement.refine_pending() is not None:
            now = positions(obj)
            if not np.array_equal(now, shown[-1]):
                shown.append(now)
                written_at.append(clock.now - start)
                pending = list(redraws)
            bpy.context.view_layer.update()
            if pending:
                clock.now += pending.pop(0)
        return written_at

    drag(empty, 1.0)
    settle(clock)
    clock.tick = refinement.SLICE_SECONDS / 4
    assert len(refine(clock.now)) >= 2
    clock.tick = 0.0
    drag(empty, -0.5)
    # Measured over the last refinement's previews, the cost spaces this one's first.
    shortest = sum(redraws) / refinement.PREVIEW_SHARE
    assert refinement._preview_interval(refinement._running[obj.session_uid]) >= shortest
    start = clock.now
    settle(clock)
    clock.tick = refinement.SLICE_SECONDS / 4
    written_at = refine(start)
    assert stats(obj).result == "refined"
    assert all(time >= shortest for time in written_at[:-1])  # the last is the result


def test_a_move_interrupts_the_refinement_and_its_result_is_never_written(
    bound_strip, interactive, clock
):
    obj, empty = bound_strip
    drag(empty, 1.0)
    settle(clock)
    clock.tick = refinement.SLICE_SECONDS / 4  # a slice runs a few pieces
    assert refinement.refine_pending() == 0.0  # not converged yet: called again at once
    interrupted = refinement._running[obj.session_uid].refinement
    assert interrupted.pieces > 0 and not interrupted.done

    drag(empty, -0.7)  # the handles move again: the interactive path answers

    assert stats(obj).result == "interactive"
    answered = positions(obj)
    assert refinement._running[obj.session_uid].refinement is not interrupted
    assert interrupted.stale
    assert refinement.refine_pending() > 0  # the new one waits for the handles to settle
    np.testing.assert_array_equal(positions(obj), answered)
    settle(clock)
    clock.tick = 0.0
    refine_to_the_end(clock)
    assert interrupted.positions is None  # never finished, never written
    refined = positions(obj)
    np.testing.assert_array_equal(refined, cold_converged(obj))


def test_no_slice_exceeds_its_budget_when_its_pieces_are_alike(
    bound_strip, interactive, clock, monkeypatch
):
    obj, empty = bound_strip
    drag(empty, 1.0)
    settle(clock)
    # Every piece lasts `piece` on the clock (seven fit in a slice, an eighth would
    # overrun it); reading the clock costs nothing.
    piece = refinement.SLICE_SECONDS / 7.5
    step = Refinement.step

    def timed_step(self):
        clock.now += piece
        return step(self)

    monkeypatch.setattr(Refinement, "step", timed_step)
    slices = []
    while True:
        begin = clock.now
        interval = refinement.refine_pending()
        slices.append(clock.now - begin)
        if interval is None:
            break
    assert len(slices) > 1
    assert max(slices) <= refinement.SLICE_SECONDS
    # A slice ends only when one more piece, budgeted with the margin, might not fit.
    margin = EXPECTED_MARGIN * piece
    assert all(length > refinement.SLICE_SECONDS - margin for length in slices[:-1])
    assert stats(obj).result == "refined"


def test_reset_or_a_frame_change_drops_the_refinement(bound_strip, interactive, clock):
    obj, empty = bound_strip
    drag(empty, 1.0)
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)  # solved cold, converged
    assert refinement.refining_names() == set()
    converged = positions(obj)
    drag(empty, 0.3)
    assert refinement.refining_names() == {obj.name}
    lifecycle.reset(obj)  # the rest shape, the Empties at their bind poses
    rest = positions(obj)
    settle(clock)
    assert refinement.refine_pending() is None
    np.testing.assert_array_equal(positions(obj), rest)
    assert refinement.label(obj) == ""
    assert np.abs(converged - rest).max() > 0


def test_a_drag_back_to_the_bind_pose_shows_the_rest_shape_with_nothing_to_refine(
    bound_strip, interactive, clock
):
    obj, empty = bound_strip
    rest = positions(obj)
    bind_pose = empty.matrix_world.copy()
    drag(empty, 1.0)
    assert refinement.refining_names() == {obj.name}
    empty.matrix_world = bind_pose  # within the tolerance: the exact rest shape, no solve
    bpy.context.view_layer.update()
    np.testing.assert_array_equal(positions(obj), rest)
    assert stats(obj).result == "converged"
    assert refinement.refining_names() == set()
    assert obj.laplace_deform.status == ""
    settle(clock)
    assert refinement.refine_pending() is None
    np.testing.assert_array_equal(positions(obj), rest)


def test_after_reset_a_drag_starts_afresh_as_after_bind(bound_strip, interactive, clock):
    obj, empty = bound_strip
    drag(empty, 1.0)
    first = positions(obj)
    drag(empty, 0.5)  # further: the next step would warm-start from this shape
    lifecycle.reset(obj)
    assert stats(obj).result == "converged"
    drag(empty, 1.0)  # the first step's pose again
    assert stats(obj).result == "interactive"
    np.testing.assert_array_equal(positions(obj), first)


def test_a_frame_rendered_twice_after_refined_drags_gives_the_same_mesh(
    bound_strip, interactive, clock
):
    obj, empty = bound_strip
    scene = bpy.context.scene
    empty.rotation_euler = Euler((0.0, np.radians(80.0), 0.0))
    empty.location.z += 1.0
    empty.keyframe_insert("rotation_euler", frame=4)
    empty.keyframe_insert("location", frame=4)
    shapes = []
    for lift in (0.5, -1.5):
        drag(empty, lift)  # a drag away from the keyed pose, then refined
        settle(clock)
        refine_to_the_end(clock)
        assert stats(obj).result == "refined"
        scene.frame_set(4)
        assert stats(obj).result == "converged"
        shapes.append(positions(obj))
    np.testing.assert_array_equal(shapes[0], shapes[1])


def test_background_blender_never_refines(bound_strip):
    obj, empty = bound_strip
    drag(empty, 1.0)
    assert stats(obj).result == "converged"  # nothing would refine it later
    assert refinement.refining_names() == set()
    assert not bpy.app.timers.is_registered(refinement.refine_pending)


@pytest.mark.parametrize("operation", ["reset", "apply", "unbind"])
def test_reset_apply_or_unbind_of_a_refined_shape_clears_its_converged_note(
    bound_strip, interactive, clock, operation
):
    obj, empty = bound_strip
    drag(empty, 1.0)
    settle(clock)
    refine_to_the_end(clock)
    assert refinement.label(obj) == refinement.CONVERGED
    getattr(laplace_addon, operation)(obj)
    assert refinement.label(obj) == ""
    assert refinement.CONVERGED not in labels(draw_panel())


def test_a_drag_from_the_bind_pose_starts_from_the_rest_shape_not_the_last_drag(
    bound_strip, interactive, clock
):
    obj, empty = bound_strip
    rest_location, rest_rotation = empty.location.copy(), empty.rotation_euler.copy()
    drag(empty, 1.0)
    first = positions(obj)
    drag(empty, -0.4)  # elsewhere: the engine's warm start is now this shape
    empty.location, empty.rotation_euler = rest_location, rest_rotation
    bpy.context.view_layer.update()  # back at the bind pose: the rest shape is shown
    np.testing.assert_allclose(positions(obj), lifecycle.current_binding(obj).deformer.rest)
    drag(empty, 1.0)
    # The same interactive shape as the first drag from the rest shape, not one
    # continued from the shape the engine held before the return.
    np.testing.assert_array_equal(positions(obj), first)


def test_a_reduced_drag_is_refined_to_the_converged_shape(bound_strip, interactive, clock):
    obj, empty = bound_strip
    obj.laplace_deform.drag_model = "subspace"
    drag(empty, 1.0)
    # The changed setting rebound the object with the reduced model, which took the drag.
    assert stats(obj).result == "interactive" and stats(obj).subspace_controls > 0
    shown = positions(obj)
    settle(clock)
    refine_to_the_end(clock)
    refined = positions(obj)
    assert stats(obj).result == "refined" and stats(obj).converged
    cold = cold_converged(obj)
    np.testing.assert_array_equal(refined, cold)
    assert np.abs(shown - cold).max() > 0


def test_a_defect_in_a_refinement_ends_it_keeps_the_shape_and_says_why(
    bound_strip, interactive, clock, monkeypatch, capfd
):
    obj, empty = bound_strip
    drag(empty, 1.0)
    shown = positions(obj)
    settle(clock)

    def fail(self, *_args, **_kwargs):
        raise RuntimeError("a defect")

    monkeypatch.setattr(Refinement, "run", fail)
    assert refinement.refine_pending() is None  # nothing left to refine: the timer ends
    assert refinement.refining_names() == set()
    np.testing.assert_array_equal(positions(obj), shown)
    assert obj.laplace_deform.status == (
        "cannot solve 'Strip': internal error (RuntimeError: a defect); "
        "the system console has the details"
    )
    assert "RuntimeError: a defect" in capfd.readouterr().err


def test_a_rebind_from_the_file_builds_the_reduced_model_at_the_first_drag(
    bound_strip, interactive, monkeypatch
):
    obj, empty = bound_strip
    monkeypatch.setattr(arap, "SUBSPACE_FROM", 1)  # "auto" takes the reduced model here
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    assert stats(obj).drag_model == "subspace" and stats(obj).subspace_controls > 0
    lifecycle.rebind_from_file(obj)  # as after loading the file, or an undo
    assert stats(obj).drag_model == "subspace" and stats(obj).subspace_controls == 0
    drag(empty, 1.0)
    assert stats(obj).result == "interactive" and stats(obj).subspace_controls > 0


def test_bind_without_the_memory_for_the_reduced_model_drags_with_the_iterations(
    bound_strip, interactive, monkeypatch, capfd
):
    obj, empty = bound_strip
    monkeypatch.setattr(arap, "SUBSPACE_FROM", 1)

    def no_room(*_args, **_kwargs):
        raise MemoryError

    monkeypatch.setattr(arap, "ArapSubspace", no_room)
    capfd.readouterr()
    assert bpy.ops.laplace.bind() == {"FINISHED"}  # the binding stands, and says why
    assert obj.laplace_deform.is_bound
    assert (
        "Warning: Out of memory for the reduced drag model: drags run the full iterations"
        in capfd.readouterr().out
    )
    assert stats(obj).drag_model == "iterations"
    # The ARAP panel says why, where it would say "Auto: Reduced at this size".
    assert "Full: no memory for Reduced" in draw_arap_panel()
    drag(empty, 1.0)
    assert stats(obj).result == "interactive"
    assert stats(obj).iterations == arap.INTERACTIVE_ITERATIONS
    obj.laplace_deform.drag_model = "subspace"  # named, and short of memory the same
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    assert "Full: no memory for Reduced" in draw_arap_panel()


def test_a_renamed_object_is_refined_and_its_note_follows_it(bound_strip, interactive, clock):
    obj, empty = bound_strip
    drag(empty, 1.0)
    shown = positions(obj)
    settle(clock)
    clock.tick = refinement.SLICE_SECONDS / 4  # a slice runs a few pieces
    refinement.refine_pending()  # under way
    assert stats(obj).result == "interactive"
    obj.name = "Renamed"  # in the Outliner, while it refines
    assert refinement.label(obj) == refinement.REFINING
    refine_to_the_end(clock)
    assert stats(obj).result == "refined"
    refined = positions(obj)
    assert np.abs(refined - shown).max() > 0
    np.testing.assert_array_equal(refined, cold_converged(obj))
    assert refinement.label(obj) == refinement.CONVERGED
    # Another object given the old name is not the refined one.
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.name = "Strip"
    assert refinement.label(bpy.context.object) == ""
