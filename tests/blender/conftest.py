"""Fixtures for the Blender layer, run on the real ``bpy`` module (headless)."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="the Blender layer tests need the bpy module")

import laplace_addon  # noqa: E402 (after the bpy check, so a missing bpy skips)
from laplace_addon.blender import mesh_io, poses, session  # noqa: E402


@pytest.fixture
def empty_scene():
    """A factory-settings scene with no objects."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


@pytest.fixture
def grid(empty_scene):
    """A 2 × 2 grid mesh object of quads, active and selected."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=10, y_subdivisions=10, size=2.0)
    return bpy.context.object


@pytest.fixture
def addon(empty_scene):
    """The add-on registered (from the checkout) for one test."""
    laplace_addon.register()
    yield laplace_addon
    laplace_addon.unregister()


@pytest.fixture
def bound_strip(addon):
    """``make_strip`` with ``set_up_handles`` (arap), bound; returns (object, Empty)."""
    return bind_strip("arap")


@pytest.fixture
def bound_lse_strip(addon):
    """``bound_strip`` with ``lse``: a direct solve, whose result depends only on the pose."""
    return bind_strip("lse")


def bind_strip(method):
    obj = make_strip()
    empty = set_up_handles(obj, method=method)
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    return obj, empty


def make_strip(name="Strip", length=4.0, segments=24, width=2):
    """A subdivided box (length along x) with groups "fixed" (x at min) and "tip" (x at max).

    Built from a cube through the subdivide operator, so quads, like a user's mesh.
    """
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    obj = bpy.context.object
    obj.name = name
    obj.scale = (length, 0.5 * width, 0.5 * width)
    bpy.ops.object.transform_apply(scale=True)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=segments // 2)
    bpy.ops.object.mode_set(mode="OBJECT")
    positions = mesh_io.read_positions(obj.data)
    x = positions[:, 0]
    mesh_io.set_vertex_group(obj, "fixed", np.flatnonzero(x < x.min() + 1e-6))
    mesh_io.set_vertex_group(obj, "tip", np.flatnonzero(x > x.max() - 1e-6))
    return obj


def add_empty(name, location):
    empty = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(empty)
    empty.location = location
    bpy.context.view_layer.update()
    return empty


def set_up_handles(obj, method="arap"):
    """Anchors "fixed", one handle "tip" on a new Empty at the tip's centroid; returns it."""
    settings = obj.laplace_deform
    settings.anchor_group = "fixed"
    settings.method = method
    tip = mesh_io.vertex_group_indices(obj, "tip")
    centroid = mesh_io.read_positions(obj.data)[tip].mean(axis=0)
    world = np.array(obj.matrix_world) @ np.append(centroid, 1.0)
    empty = add_empty(f"{obj.name} tip", world[:3].tolist())
    handle = settings.handles.add()
    handle.vertex_group = "tip"
    handle.empty = empty
    poses.record_reference(obj, handle)  # as Add Handle does
    return empty


def bound_names():
    """Names of the objects that have a binding in this session."""
    return {obj.name for obj in bpy.data.objects if session.lookup_any(obj) is not None}


def activate(obj):
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def select_in_edit_mode(obj, indices):
    """`obj` in Edit Mode with exactly the vertices `indices` selected."""
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="DESELECT")
    bpy.ops.object.mode_set(mode="OBJECT")
    selected = np.zeros(len(obj.data.vertices), dtype=bool)
    selected[indices] = True
    obj.data.vertices.foreach_set("select", selected)
    bpy.ops.object.mode_set(mode="EDIT")
