"""The distortion written with each solve, and shown in the viewport, in real bpy."""

import bpy
import numpy as np
import pytest
from mathutils import Matrix

from laplace_addon.blender import api, distortion, mesh_io
from laplace_addon.core import distortion as core_distortion
from laplace_addon.core.distortion import vertex_distortion

from .conftest import activate, make_strip


def view_shadings():
    return [
        space.shading
        for area in bpy.context.screen.areas
        if area.type == "VIEW_3D"
        for space in area.spaces
        if space.type == "VIEW_3D"
    ]


def lift(obj, empty, height=1.0):
    empty.location.z += height
    bpy.context.view_layer.update()


@pytest.mark.parametrize("kind", ["stretch", "arap"])
def test_each_solve_writes_the_distortion_of_the_shape(bound_strip, kind):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    obj.laplace_deform.distortion = kind
    lift(obj, empty)

    values = np.empty(len(obj.data.vertices), dtype=np.float32)
    obj.data.attributes[distortion.VALUE_ATTRIBUTE].data.foreach_get("value", values)
    shown = mesh_io.read_positions(obj.data)
    expected = vertex_distortion(rest, shown, mesh_io.loop_triangles(obj.data), kind)
    # The solve is float64, the mesh float32: the two agree to single precision.
    np.testing.assert_allclose(values, expected, atol=2e-4)
    assert values.max() > 0.01  # the lift does strain the strip
    rgba = np.empty(len(values) * 4, dtype=np.float32)
    obj.data.color_attributes[distortion.COLOR_ATTRIBUTE].data.foreach_get("color", rgba)
    rgba = rgba.reshape(-1, 4)
    np.testing.assert_allclose(rgba[np.argmax(values)], [*distortion._RAMP[-1], 1.0], atol=1e-6)
    np.testing.assert_allclose(rgba[np.argmin(values)][2], distortion._RAMP[0][2], atol=0.05)

    activate(obj)
    assert bpy.ops.laplace.reset() == {"FINISHED"}
    obj.data.attributes[distortion.VALUE_ATTRIBUTE].data.foreach_get("value", values)
    assert values.max() < 1e-12  # the rest shape: rigid, to rounding


def test_off_computes_nothing_and_removes_what_an_earlier_solve_wrote(bound_strip, monkeypatch):
    obj, empty = bound_strip
    obj.laplace_deform.distortion = "stretch"
    lift(obj, empty)
    assert distortion.VALUE_ATTRIBUTE in obj.data.attributes

    def refuse(*_args, **_kwargs):
        raise AssertionError("distortion computed while off")

    monkeypatch.setattr(core_distortion.Distortion, "__init__", refuse)
    monkeypatch.setattr(core_distortion.Distortion, "of", refuse)
    obj.laplace_deform.distortion = "none"
    lift(obj, empty)
    assert obj.laplace_deform.status == ""
    assert distortion.VALUE_ATTRIBUTE not in obj.data.attributes
    assert distortion.COLOR_ATTRIBUTE not in obj.data.attributes


def test_the_measure_is_built_once_per_binding_not_per_solve(bound_strip, monkeypatch):
    obj, empty = bound_strip
    obj.laplace_deform.distortion = "arap"
    built = []
    original = core_distortion.Distortion.__init__

    def counted(self, *arguments, **keywords):
        built.append(arguments[-1] if arguments else keywords.get("kind"))
        original(self, *arguments, **keywords)

    monkeypatch.setattr(core_distortion.Distortion, "__init__", counted)
    for _ in range(3):
        lift(obj, empty)
    assert built == ["arap"]


def test_show_distortion_colours_the_viewport_and_toggles_back(bound_strip):
    obj, empty = bound_strip
    obj.data.color_attributes.new("paint", "BYTE_COLOR", "CORNER")
    obj.data.color_attributes.active_color_name = "paint"
    shadings = view_shadings()
    assert shadings
    for shading in shadings:
        shading.color_type = "OBJECT"
    activate(obj)
    with pytest.raises(RuntimeError, match="no distortion to show"):
        bpy.ops.laplace.show_distortion()

    obj.laplace_deform.distortion = "arap"
    lift(obj, empty)
    assert bpy.ops.laplace.show_distortion() == {"FINISHED"}
    assert {shading.color_type for shading in shadings} == {"VERTEX"}
    assert obj.data.color_attributes.active_color.name == distortion.COLOR_ATTRIBUTE
    assert distortion.shown(obj)

    assert bpy.ops.laplace.show_distortion() == {"FINISHED"}
    assert {shading.color_type for shading in shadings} == {"OBJECT"}
    assert obj.data.color_attributes.active_color.name == "paint"
    assert not distortion.shown(obj)


def test_deform_object_writes_it_too(addon):
    obj = make_strip()
    obj.laplace_deform.distortion = "stretch"
    api.deform_object(obj, anchors="fixed", handles={"tip": Matrix.Translation((0, 0, 1))})
    values = np.empty(len(obj.data.vertices), dtype=np.float32)
    obj.data.attributes[distortion.VALUE_ATTRIBUTE].data.foreach_get("value", values)
    assert values.max() > 0.01
