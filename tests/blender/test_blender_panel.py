"""The sidebar panel as the user reads it: current status, figures of the binding shown."""

import bpy

from laplace_addon.blender import handlers, scheduler

from .conftest import activate
from .layouts import RecordingLayout


def draw_panel(context=None):
    """The (kind, args, kwargs) calls of one draw of the Laplace panel."""
    calls = []
    panel = type("PanelStandIn", (), {"layout": RecordingLayout(calls)})()
    bpy.types.LAPLACE_PT_deform.draw(panel, context or bpy.context)
    return calls


def labels(calls):
    return [kwargs.get("text") for kind, _, kwargs in calls if kind == "label"]


def enter_and_leave_edit_mode(obj):
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.context.view_layer.update()
    assert "is in Edit Mode" in obj.laplace_deform.status
    bpy.ops.object.mode_set(mode="OBJECT")


def test_leaving_edit_mode_clears_its_status_at_the_mode_switch(bound_strip):
    obj, _ = bound_strip
    enter_and_leave_edit_mode(obj)
    # Interactive Blender notifies the Object.mode subscription before any
    # other update; the background cannot deliver it, so it is called as Blender would.
    handlers.on_live_switched()
    assert obj.laplace_deform.status == ""
    assert not any("is in Edit Mode" in text for text in labels(draw_panel()))


def test_a_slow_object_loses_a_stale_status_too(bound_strip, monkeypatch):
    # A slow object's updates only mark it pending when its handles moved;
    # an update with nothing to solve must still clear what no longer holds.
    obj, _ = bound_strip
    enter_and_leave_edit_mode(obj)
    monkeypatch.setattr(scheduler, "interactive", lambda: True)
    monkeypatch.setattr(scheduler, "is_slow", lambda _obj: True)
    scheduler.update(obj, None, may_defer=True)
    assert obj.laplace_deform.status == ""
    assert scheduler.pending_names() == set()


def test_unbind_clears_the_figures_and_not_bound_shows_none(bound_strip):
    obj, empty = bound_strip
    empty.location.z += 0.5
    bpy.context.view_layer.update()
    settings = obj.laplace_deform
    assert settings.bind_seconds > 0 and settings.solve_seconds > 0
    assert any(text.startswith("Solve:") for text in labels(draw_panel()))

    activate(obj)
    assert bpy.ops.laplace.unbind() == {"FINISHED"}

    assert (settings.bind_seconds, settings.solve_seconds) == (0.0, 0.0)
    assert (settings.last_iterations, settings.max_residual) == (0, 0.0)
    shown = labels(draw_panel())
    assert "Not bound" in shown
    assert not any(text.startswith(("Bind:", "Solve:", "Iterations:")) for text in shown)


def test_the_panel_stays_while_a_bound_handles_empty_is_active(bound_strip):
    obj, empty = bound_strip
    activate(empty)
    assert bpy.types.LAPLACE_PT_deform.poll(bpy.context)

    empty.location.z += 0.5  # a drag step: the live solve runs
    bpy.context.view_layer.update()
    shown = labels(draw_panel())

    assert "Mesh: Strip" in shown and "Handle: tip" in shown
    settings = obj.laplace_deform
    assert f"Solve: {settings.solve_seconds * 1000:.1f} ms" in shown
    assert f"Iterations: {settings.last_iterations}" in shown
    assert f"Largest residual: {settings.max_residual:.2e}" in shown
    settings.status = "the latest solve failed"
    assert "the latest solve failed" in labels(draw_panel())


def test_the_panel_leaves_for_an_empty_that_drives_no_bound_handle(bound_strip):
    obj, empty = bound_strip
    other = bpy.data.objects.new("Unrelated", None)
    bpy.context.scene.collection.objects.link(other)
    activate(other)
    assert not bpy.types.LAPLACE_PT_deform.poll(bpy.context)

    activate(obj)
    assert bpy.ops.laplace.unbind() == {"FINISHED"}
    activate(empty)
    assert not bpy.types.LAPLACE_PT_deform.poll(bpy.context)
