"""The deformation's local distortion, written with each solve and shown in the viewport.

With ``obj.laplace_deform.distortion`` set to ``"stretch"`` or ``"arap"``, every
write of a solved shape also writes, per vertex (``core.distortion``):

    laplace_distortion         FLOAT point attribute, (n,): the dimensionless
                               distortion (0 where the motion is locally rigid)
    laplace_distortion_color   FLOAT_COLOR point attribute, (n, 4): the same,
                               blue (0) → green → yellow → red (the largest
                               value of the shape, and never below ``FULL_SCALE_FLOOR``)

Both are visible attributes, for the user's own shaders and Geometry Nodes.
``"none"`` (the default) computes nothing and removes them at the next write.
**Show Distortion** (``toggle_display``) makes the colour attribute the
mesh's active one and the Workbench's Solid shading colour it by attribute
(colour type "Attribute", identifier ``VERTEX``);
pressing it again puts both back as they were.
"""

import bpy
import numpy as np

from . import mesh_io
from .shape_keys import setting

VALUE_ATTRIBUTE = "laplace_distortion"
COLOR_ATTRIBUTE = "laplace_distortion_color"
# The colours saturate at the shape's largest distortion, but never at less than
# this: a nearly rigid edit (rounding, a tiny move) stays blue instead of
# showing its noise in full colour.
FULL_SCALE_FLOOR = 0.01
# Blue, green, yellow, red at 0, 1/3, 2/3 and 1 of the full scale.
_RAMP = np.array([[0.05, 0.15, 0.9], [0.1, 0.8, 0.2], [0.95, 0.85, 0.1], [0.9, 0.05, 0.05]])


def colors(values):
    """(n, 4) float32 RGBA for (n,) distortion values, see the module docstring."""
    values = np.asarray(values, dtype=np.float64)
    scale = max(float(values.max(initial=0.0)), FULL_SCALE_FLOOR)
    position = np.clip(values / scale, 0.0, 1.0) * (len(_RAMP) - 1)
    low = np.minimum(position.astype(np.int64), len(_RAMP) - 2)
    blend = (position - low)[:, None]
    rgba = np.ones((len(values), 4), dtype=np.float32)
    rgba[:, :3] = (1.0 - blend) * _RAMP[low] + blend * _RAMP[low + 1]
    return rgba


def write(obj, positions, measure):
    """Write `obj`'s distortion attributes for its (n, 3) solved `positions`, if asked.

    `measure(kind)` gives the ``core.distortion.Distortion`` of that kind against
    the rest shape (a binding keeps one, built once). Returns the (n,) values, or
    None when the setting is off (the attributes are then removed if a previous
    write left them).
    """
    kind = setting(obj, "distortion", "none")
    if kind == "none":
        _remove(obj.data)
        return None
    values = measure(kind).of(positions)
    _write_values(obj.data, values)
    return values


def write_rest(obj):
    """Write `obj`'s distortion attributes for its rest shape: zero, nothing to measure."""
    if setting(obj, "distortion", "none") == "none":
        _remove(obj.data)
    else:
        _write_values(obj.data, np.zeros(len(obj.data.vertices)))


def _remove(mesh):
    for name in (VALUE_ATTRIBUTE, COLOR_ATTRIBUTE):
        mesh_io.remove_attribute(mesh, name)


def _write_values(mesh, values):
    value_attribute = _attribute(mesh, VALUE_ATTRIBUTE, "FLOAT")
    value_attribute.data.foreach_set("value", values.astype(np.float32))
    color_attribute = _attribute(mesh, COLOR_ATTRIBUTE, "FLOAT_COLOR")
    color_attribute.data.foreach_set("color", colors(values).ravel())


def _attribute(mesh, name, data_type):
    attribute = mesh.attributes.get(name)
    if attribute is not None and attribute.domain == "POINT" and attribute.data_type == data_type:
        return attribute  # rewritten in place: a live drag writes it every solve
    mesh_io.remove_attribute(mesh, name)
    return mesh.attributes.new(name, data_type, "POINT")


def shown(obj):
    """True while ``toggle_display`` shows `obj`'s distortion."""
    return bool(obj.laplace_deform.distortion_shown_from)


def _view_shadings(screen):
    screens = [screen] if screen is not None else list(bpy.data.screens)
    return [
        space.shading
        for each in screens
        for area in each.areas
        if area.type == "VIEW_3D"
        for space in area.spaces
        if space.type == "VIEW_3D"
    ]


def toggle_display(obj, screen):
    """Colour the 3D Views of `screen` (all screens if None) by `obj`'s distortion, or undo it.

    Showing remembers the Solid shading's colour type and the mesh's active
    colour attribute in ``distortion_shown_from``; hiding restores them.
    Returns True when it is now shown.
    """
    settings = obj.laplace_deform
    colors_of_mesh = obj.data.color_attributes
    shadings = _view_shadings(screen)
    if shown(obj):
        color_type, _, active_name = settings.distortion_shown_from.partition("|")
        for shading in shadings:
            if shading.color_type == "VERTEX":
                shading.color_type = color_type
        if active_name in colors_of_mesh:
            colors_of_mesh.active_color_name = active_name
        settings.distortion_shown_from = ""
        return False
    attribute = colors_of_mesh.get(COLOR_ATTRIBUTE)
    if attribute is None:
        raise ValueError(
            f"'{obj.name}' has no distortion to show: choose Stretch or ARAP under "
            "Distortion, then solve (move a handle or Bind)"
        )
    color_type = shadings[0].color_type if shadings else "MATERIAL"
    active = colors_of_mesh.active_color
    settings.distortion_shown_from = f"{color_type}|{active.name if active else ''}"
    colors_of_mesh.active_color_name = COLOR_ATTRIBUTE
    for shading in shadings:
        shading.color_type = "VERTEX"
    return True
