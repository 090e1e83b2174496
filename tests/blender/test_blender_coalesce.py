"""Slow live solves coalesce into one timer solve at the latest Empty pose.

The ``bpy`` module runs in background mode, where timers never fire and the
add-on never defers; these tests make it take the interactive path
(``scheduler.interactive``) and call the timer's callback themselves.
"""

import math

import bpy
import numpy as np
import pytest

import laplace_addon
from laplace_addon.blender import mesh_io, scheduler, session

from .conftest import activate, make_strip, set_up_handles

MOVES = 5


@pytest.fixture
def interactive(monkeypatch):
    """Blender as with a window: timers would run, slow solves may be deferred."""
    monkeypatch.setattr(scheduler, "interactive", lambda: True)


def every_solve_is_fast(monkeypatch):
    """Whatever the machine's load: no solve exceeds the budget."""
    monkeypatch.setattr(scheduler, "FRAME_BUDGET_SECONDS", math.inf)


def every_solve_is_slow(monkeypatch):
    """Every solve exceeds the budget, even an object's first (unmeasured) one."""
    monkeypatch.setattr(scheduler, "FRAME_BUDGET_SECONDS", -math.inf)


def deform_calls(obj):
    binding = session.lookup(obj, mesh_io.topology_signature(obj.data))
    return binding.deformer.stats.deform_calls


def positions(obj):
    return mesh_io.read_positions(obj.data)


def timer_waits():
    return bpy.app.timers.is_registered(scheduler.solve_pending)


def move_to(empty, z):
    empty.location.z = z
    bpy.context.view_layer.update()


def drag(empty, start, steps=MOVES):
    """`steps` rapid moves up by 0.2 each, an update after each; returns the last height."""
    heights = start + 0.2 * np.arange(1, steps + 1)
    for z in heights:
        move_to(empty, z)
    return heights[-1]


def test_slow_updates_coalesce_into_one_solve_at_the_latest_pose(
    bound_lse_strip, interactive, monkeypatch
):
    obj, empty = bound_lse_strip
    start = empty.location.z
    # The shape a synchronous update gives at the drag's last pose, then elsewhere.
    every_solve_is_fast(monkeypatch)
    move_to(empty, start + 0.2 * MOVES)
    expected = positions(obj)
    move_to(empty, start + 0.1)
    before = positions(obj)
    every_solve_is_slow(monkeypatch)
    calls = deform_calls(obj)

    drag(empty, start)

    assert deform_calls(obj) == calls  # nothing solved during the drag
    np.testing.assert_array_equal(positions(obj), before)
    assert timer_waits() and scheduler.pending_names() == {obj.name}

    assert scheduler.solve_pending() is None  # one-shot

    assert deform_calls(obj) == calls + 1
    np.testing.assert_allclose(positions(obj), expected, atol=1e-6)
    assert scheduler.pending_names() == set()
    # The update the written mesh causes finds nothing moved: no new request.
    bpy.context.view_layer.update()
    assert deform_calls(obj) == calls + 1 and scheduler.pending_names() == set()
    assert obj.laplace_deform.status == ""

    # Having returned None the timer is gone; the next drag registers it again.
    bpy.app.timers.unregister(scheduler.solve_pending)
    drag(empty, start + 1.0)
    assert timer_waits() and deform_calls(obj) == calls + 1


def test_an_object_renamed_while_its_solve_waits_is_solved(
    bound_lse_strip, interactive, monkeypatch
):
    obj, empty = bound_lse_strip
    every_solve_is_slow(monkeypatch)
    calls = deform_calls(obj)
    before = positions(obj)
    drag(empty, empty.location.z)
    assert timer_waits() and deform_calls(obj) == calls
    obj.name = "Renamed"  # a script, between the move and the timer
    assert scheduler.pending_names() == {"Renamed"}
    # Another object taking the old name is not the one waiting.
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.name = "Strip"

    scheduler.solve_pending()

    assert deform_calls(obj) == calls + 1
    assert np.abs(positions(obj) - before).max() > 0.5
    assert scheduler.pending_names() == set() and obj.laplace_deform.status == ""


def test_fast_updates_stay_synchronous(bound_lse_strip, interactive, monkeypatch):
    obj, empty = bound_lse_strip
    every_solve_is_fast(monkeypatch)
    calls = deform_calls(obj)

    drag(empty, empty.location.z)

    assert deform_calls(obj) == calls + MOVES
    assert not timer_waits() and scheduler.pending_names() == set()


def test_a_slow_object_stays_deferred_until_a_solve_takes_under_half_a_frame(
    bound_lse_strip, interactive, monkeypatch
):
    obj, empty = bound_lse_strip
    frame = scheduler.FRAME_BUDGET_SECONDS
    # Each live solve lasts the next of these on the scheduler's clock.
    durations = iter([1.5 * frame, 0.75 * frame, 0.25 * frame])
    clock = [0.0]
    solve_live = scheduler.lifecycle.solve_live

    def timed_solve_live(*args, **kwargs):
        solved = solve_live(*args, **kwargs)
        if solved:
            clock[0] += next(durations)
        return solved

    monkeypatch.setattr(scheduler.lifecycle, "solve_live", timed_solve_live)
    monkeypatch.setattr(scheduler, "perf_counter", lambda: clock[0])
    height = empty.location.z
    calls = deform_calls(obj)

    def move_and_count_solves():
        nonlocal height, calls
        height += 0.2
        move_to(empty, height)
        solved, calls = deform_calls(obj) - calls, deform_calls(obj)
        return solved

    assert move_and_count_solves() == 1  # unmeasured: solved at once, 1.5 frames
    assert move_and_count_solves() == 0 and scheduler.pending_names() == {obj.name}
    scheduler.solve_pending()  # 0.75 of a frame: fast enough, but not by the margin
    calls = deform_calls(obj)
    assert move_and_count_solves() == 0 and scheduler.pending_names() == {obj.name}
    scheduler.solve_pending()  # a quarter of a frame: fast again
    calls = deform_calls(obj)
    assert move_and_count_solves() == 1 and scheduler.pending_names() == set()


def test_background_mode_stays_synchronous_however_slow(bound_lse_strip, monkeypatch):
    obj, empty = bound_lse_strip
    every_solve_is_slow(monkeypatch)
    calls = deform_calls(obj)

    drag(empty, empty.location.z)

    assert deform_calls(obj) == calls + MOVES
    assert not timer_waits()


def test_frame_changes_stay_synchronous_however_slow(bound_lse_strip, interactive, monkeypatch):
    obj, empty = bound_lse_strip
    rest = positions(obj)
    tip = mesh_io.vertex_group_indices(obj, "tip")
    start = empty.location.copy()
    empty.keyframe_insert("location", frame=1)
    empty.location.z += 1.0
    empty.keyframe_insert("location", frame=5)
    empty.location = start
    every_solve_is_slow(monkeypatch)

    bpy.context.scene.frame_set(5)

    np.testing.assert_allclose(positions(obj)[tip], rest[tip] + [0, 0, 1.0], atol=1e-5)
    assert scheduler.pending_names() == set()


def test_a_failure_at_timer_time_goes_to_the_status(bound_lse_strip, interactive, monkeypatch):
    obj, empty = bound_lse_strip
    every_solve_is_slow(monkeypatch)
    drag(empty, empty.location.z)
    before = positions(obj)
    bpy.ops.object.mode_set(mode="EDIT")

    scheduler.solve_pending()

    assert "is in Edit Mode" in obj.laplace_deform.status
    bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_array_equal(positions(obj), before)


def test_objects_deleted_or_no_longer_live_are_skipped(bound_lse_strip, interactive, monkeypatch):
    obj, empty = bound_lse_strip
    other = make_strip("Other")
    other_empty = set_up_handles(other, method="lse")
    activate(other)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    every_solve_is_slow(monkeypatch)
    drag(empty, empty.location.z)
    drag(other_empty, other_empty.location.z)
    assert scheduler.pending_names() == {"Strip", "Other"}
    before = positions(other)
    other.laplace_deform.live = False
    bpy.data.objects.remove(obj)

    assert scheduler.solve_pending() is None

    np.testing.assert_array_equal(positions(other), before)
    assert scheduler.pending_names() == set()


def test_loading_a_file_drops_the_pending_solves(
    bound_lse_strip, interactive, monkeypatch, tmp_path
):
    obj, empty = bound_lse_strip
    every_solve_is_fast(monkeypatch)
    move_to(empty, empty.location.z + 0.1)  # measured
    path = str(tmp_path / "pending.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    # Measured solves are slow, unmeasured ones fast.
    monkeypatch.setattr(scheduler, "FRAME_BUDGET_SECONDS", 0.0)
    drag(empty, empty.location.z)
    assert timer_waits()

    bpy.ops.wm.open_mainfile(filepath=path)

    assert not timer_waits() and scheduler.pending_names() == set()
    # Unmeasured in the new file: the next update solves at once again.
    obj, empty = bpy.data.objects["Strip"], bpy.data.objects["Strip tip"]
    move_to(empty, empty.location.z + 0.3)
    assert deform_calls(obj) == 1 and not timer_waits()


def test_unregister_removes_the_waiting_timer(empty_scene, monkeypatch):
    monkeypatch.setattr(scheduler, "interactive", lambda: True)
    laplace_addon.register()
    try:
        obj = make_strip()
        empty = set_up_handles(obj, method="lse")
        activate(obj)
        assert bpy.ops.laplace.bind() == {"FINISHED"}
        every_solve_is_slow(monkeypatch)
        drag(empty, empty.location.z)
        assert timer_waits()
    finally:
        laplace_addon.unregister()

    assert not timer_waits() and scheduler.pending_names() == set()
