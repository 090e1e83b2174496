"""The sidebar panel as the user reads it: current status, figures of the binding shown."""

import collections

import bpy

from laplace_addon.blender import handlers, properties, scheduler, session
from laplace_addon.core.methods import arap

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


# At Blender's default sidebar width (220 px, UI scale 1) a row holds about 30
# characters of its font (~6 px each) after margins and an icon; a label beside
# a field (property split, 40% of the row) about 13; one of two buttons in a row 15.
ROW_CHARACTERS, SPLIT_LABEL_CHARACTERS, BUTTON_CHARACTERS = 30, 13, 15


def sidebar_context(active, width=220):
    region = type("Region", (), {"width": width})()
    return type(
        "Context",
        (),
        {
            "active_object": active,
            "region": region,
            "preferences": bpy.context.preferences,
            "scene": bpy.context.scene,
        },
    )()


def shown_text(kind, args, kwargs):
    """The text a call puts on screen: its own, or the property's or operator's name."""
    if "text" in kwargs:
        return kwargs["text"]
    if kind in ("prop", "prop_search"):
        return args[0].bl_rna.properties[args[1]].name
    category, name = args[0].split(".")
    return getattr(getattr(bpy.ops, category), name).get_rna_type().name


def draw_everything(context):
    from .test_blender_register import draw_panels

    return draw_panels(context)


def assert_nothing_cut_off(calls):
    buttons_per_layout = collections.Counter(
        kwargs["layout"] for kind, _, kwargs in calls if kind == "operator"
    )
    for kind, args, kwargs in calls:
        if kind == "label":
            assert len(kwargs["text"]) <= ROW_CHARACTERS, kwargs["text"]
        elif kind in ("prop", "prop_search"):
            text = shown_text(kind, args, kwargs)
            limit = SPLIT_LABEL_CHARACTERS if kwargs["split"] else ROW_CHARACTERS
            assert len(text) <= limit, (text, kwargs["split"])
            if kwargs.get("expand"):
                # An expanded enum's items share the field's width, a margin each (in
                # Blender 4.3: Full and Reduced fit two to a row, Reduced not three).
                field = ROW_CHARACTERS - (SPLIT_LABEL_CHARACTERS if kwargs["split"] else 0)
                items = args[0].bl_rna.properties[args[1]].enum_items
                for item in items:
                    assert len(item.name) <= field // len(items) - 1, (args[1], item.name)
        elif kind == "operator":
            alone = buttons_per_layout[kwargs["layout"]] == 1
            limit = ROW_CHARACTERS if alone else BUTTON_CHARACTERS
            assert len(shown_text(kind, args, kwargs)) <= limit, args[0]


def test_nothing_is_cut_off_at_the_default_sidebar_width(bound_strip):
    obj, empty = bound_strip
    settings = obj.laplace_deform
    settings.distortion = "arap"  # draws Show Distortion
    settings.constraints = "soft"  # draws Soft Weight, and differs from the binding's
    settings.overlap_count = 12
    status = (
        "handle 1 of 'Strip' follows 'A Rather Long Empty Name.001' but followed "
        "'Strip tip' at bind: Bind again"
    )
    settings.status = status

    calls = draw_everything(sidebar_context(obj))
    assert_nothing_cut_off(calls)
    shown = labels(calls)
    assert "Solver settings changed:" in " ".join(shown)
    # The status is wrapped, word for word, over several lines.
    start = next(number for number, text in enumerate(shown) if text.startswith("handle 1"))
    lines = shown[start : start + 6]
    assert " ".join(lines).startswith(status) and len(lines) >= 3
    assert {"keep_negative_weights", "empty"} <= {
        args[1] for kind, args, _ in calls if kind == "prop"
    }

    # The active Empty's view, with a long mesh name.
    obj.name = "A Character Mesh With A Long Name"
    assert_nothing_cut_off(draw_everything(sidebar_context(empty)))


def test_a_wider_sidebar_wraps_the_status_over_fewer_lines(bound_strip):
    obj, _ = bound_strip
    obj.laplace_deform.status = "word " * 40

    def status_lines(width):
        return sum(1 for text in labels(draw_panel(sidebar_context(obj, width))) if "word" in text)

    assert status_lines(220) > status_lines(600) >= 2


def draw_arap_panel():
    calls = []
    panel = type("PanelStandIn", (), {"layout": RecordingLayout(calls)})()
    bpy.types.LAPLACE_PT_arap.draw(panel, bpy.context)
    return labels(calls)


def test_the_arap_panel_says_what_auto_chose_for_the_binding(bound_strip, monkeypatch):
    obj, _ = bound_strip
    settings = obj.laplace_deform
    assert settings.drag_model == "auto"
    assert "Auto: Full at this size" in draw_arap_panel()
    monkeypatch.setattr(arap, "SUBSPACE_FROM", 1)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    assert "Auto: Reduced at this size" in draw_arap_panel()
    # Bind built the reduced model, so that the first drag does not wait for it.
    assert session.lookup_any(obj).deformer.stats.subspace_controls > 0
    settings.drag_model = "subspace"  # named, not chosen: nothing to say
    assert not any(text.startswith("Auto:") for text in draw_arap_panel())


def test_the_drag_models_keep_the_numbers_files_store(addon):
    # A .blend stores an enum's number: files saved before "auto" hold Full as 0 and
    # Reduced as 1, and must read back as those.
    items = properties.LaplaceDeformSettings.bl_rna.properties["drag_model"].enum_items
    assert {item.identifier: item.value for item in items} == {
        "auto": 2,
        "iterations": 0,
        "subspace": 1,
    }
