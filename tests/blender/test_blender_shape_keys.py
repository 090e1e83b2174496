"""Meshes with shape keys: the deformation goes into a "Laplace" key of its own, in real bpy."""

import bpy
import numpy as np
import pytest
from mathutils import Matrix

from laplace_addon.blender import api, mesh_io, session, shape_keys

from .conftest import activate, make_strip, set_up_handles
from .test_blender_live import groups

LIFT = np.array([0.0, 0.0, 1.0])


def key_data(obj, name):
    return shape_keys.read_key(obj.data.shape_keys.key_blocks[name])


def evaluated_positions(obj):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return mesh_io.read_positions(obj.evaluated_get(depsgraph).data)


def make_keyed_strip():
    """``make_strip`` with a Basis and a key "Bulge" (the middle raised 0.3 along y), at 0.5."""
    obj = make_strip()
    obj.shape_key_add(name="Basis", from_mix=False)
    bulge = obj.shape_key_add(name="Bulge", from_mix=False)
    positions = shape_keys.read_key(bulge)
    middle = np.abs(positions[:, 0]) < 0.5
    positions[middle, 1] += 0.3
    shape_keys.write_key(bulge, positions)
    bulge.value = 0.5
    obj.data.shape_keys.update_tag()
    return obj


@pytest.fixture
def bound_keyed(addon):
    obj = make_keyed_strip()
    empty = set_up_handles(obj, method="lse")
    activate(obj)
    before = {name: key_data(obj, name) for name in ("Basis", "Bulge")}
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    return obj, empty, before


def lift(empty, height=1.0):
    empty.location.z += height
    bpy.context.view_layer.update()


def test_the_deformation_goes_into_its_own_key_and_the_others_blend_on_top(bound_keyed):
    obj, empty, before = bound_keyed
    keys = obj.data.shape_keys
    lift(empty)

    laplace = keys.key_blocks["Laplace"]
    assert laplace.relative_key == keys.reference_key and laplace.value == 1.0
    for name, data in before.items():  # the user's keys are untouched
        np.testing.assert_array_equal(key_data(obj, name), data)
    fixed, tip = groups(obj)
    solved = key_data(obj, "Laplace")
    rest = before["Basis"]
    np.testing.assert_allclose(solved[tip], rest[tip] + LIFT, atol=1e-5)
    np.testing.assert_allclose(solved[fixed], rest[fixed], atol=1e-6)
    bulge = before["Bulge"] - rest
    np.testing.assert_allclose(evaluated_positions(obj), solved + 0.5 * bulge, atol=1e-5)


def test_the_laplace_keys_value_is_the_edits_strength_and_can_be_keyed(bound_keyed):
    obj, empty, before = bound_keyed
    lift(empty)
    laplace = obj.data.shape_keys.key_blocks["Laplace"]
    solved, rest = key_data(obj, "Laplace"), before["Basis"]
    bulge = 0.5 * (before["Bulge"] - rest)
    scene = bpy.context.scene
    laplace.value = 0.0
    laplace.keyframe_insert("value", frame=1)
    laplace.value = 1.0
    laplace.keyframe_insert("value", frame=11)

    scene.frame_set(6)
    expected = rest + laplace.value * (solved - rest) + bulge
    assert 0.3 < laplace.value < 0.7
    np.testing.assert_allclose(evaluated_positions(obj), expected, atol=1e-5)
    scene.frame_set(1)
    np.testing.assert_allclose(evaluated_positions(obj), rest + bulge, atol=1e-5)


def test_reset_unbind_keep_their_meaning(bound_keyed):
    obj, empty, before = bound_keyed
    lift(empty)
    assert bpy.ops.laplace.reset() == {"FINISHED"}
    np.testing.assert_allclose(key_data(obj, "Laplace"), before["Basis"], atol=1e-6)

    lift(empty)
    assert bpy.ops.laplace.unbind() == {"FINISHED"}
    assert [key.name for key in obj.data.shape_keys.key_blocks] == ["Basis", "Bulge"]
    for name, data in before.items():
        np.testing.assert_array_equal(key_data(obj, name), data)


def test_apply_moves_the_edit_into_every_key_and_keeps_the_shape(bound_keyed):
    obj, empty, before = bound_keyed
    lift(empty)
    shown = evaluated_positions(obj)
    solved = key_data(obj, "Laplace")

    assert bpy.ops.laplace.apply() == {"FINISHED"}

    assert [key.name for key in obj.data.shape_keys.key_blocks] == ["Basis", "Bulge"]
    np.testing.assert_allclose(key_data(obj, "Basis"), solved, atol=1e-6)
    displacement = solved - before["Basis"]
    np.testing.assert_allclose(key_data(obj, "Bulge"), before["Bulge"] + displacement, atol=1e-5)
    np.testing.assert_allclose(evaluated_positions(obj), shown, atol=1e-5)
    assert not obj.laplace_deform.is_bound
    # Bind again: the current shape is the rest, and nothing moves.
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    np.testing.assert_allclose(evaluated_positions(obj), shown, atol=1e-5)


@pytest.mark.parametrize("keyed", [True, False])
def test_apply_as_shape_key_keeps_the_edit_as_a_named_key(addon, keyed):
    obj = make_keyed_strip() if keyed else make_strip()
    empty = set_up_handles(obj, method="lse")
    activate(obj)
    rest = shape_keys.reference_positions(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    lift(empty)
    shown = evaluated_positions(obj)

    assert bpy.ops.laplace.apply_as_shape_key(name="Lifted") == {"FINISHED"}

    names = [key.name for key in obj.data.shape_keys.key_blocks]
    assert names == (["Basis", "Bulge", "Lifted"] if keyed else ["Basis", "Lifted"])
    np.testing.assert_allclose(key_data(obj, "Basis"), rest, atol=1e-6)
    np.testing.assert_allclose(evaluated_positions(obj), shown, atol=1e-5)
    assert not obj.laplace_deform.is_bound


def test_the_shape_key_output_on_a_mesh_without_keys_and_back(addon):
    obj = make_strip()
    empty = set_up_handles(obj, method="lse")
    obj.laplace_deform.output = "SHAPE_KEY"
    activate(obj)
    rest = mesh_io.read_positions(obj.data)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    lift(empty)

    assert [key.name for key in obj.data.shape_keys.key_blocks] == ["Basis", "Laplace"]
    np.testing.assert_allclose(key_data(obj, "Basis"), rest, atol=1e-6)
    _, tip = groups(obj)
    np.testing.assert_allclose(evaluated_positions(obj)[tip], rest[tip] + LIFT, atol=1e-5)

    assert bpy.ops.laplace.unbind() == {"FINISHED"}
    assert obj.data.shape_keys is None  # Laplace made them, Unbind takes them away
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-6)


def test_undo_gives_back_the_previous_key_data(bound_keyed):
    obj, empty, before = bound_keyed
    bpy.ops.ed.undo_push(message="bound")
    lift(empty)
    bpy.ops.ed.undo_push(message="moved")

    bpy.ops.ed.undo()
    bpy.context.view_layer.update()

    obj, empty = bpy.data.objects["Strip"], bpy.data.objects["Strip tip"]
    np.testing.assert_allclose(key_data(obj, "Laplace"), before["Basis"], atol=1e-6)
    lift(empty, 0.5)  # still live after undo, from the file's binding
    _, tip = groups(obj)
    np.testing.assert_allclose(
        key_data(obj, "Laplace")[tip], before["Basis"][tip] + LIFT / 2, atol=1e-5
    )


def test_saved_and_reopened_the_key_output_carries_on(bound_keyed, tmp_path):
    obj, empty, before = bound_keyed
    lift(empty)
    path = tmp_path / "keyed.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj, empty = bpy.data.objects["Strip"], bpy.data.objects["Strip tip"]
    assert session.lookup_any(obj) is None
    assert [key.name for key in obj.data.shape_keys.key_blocks] == ["Basis", "Bulge", "Laplace"]

    lift(empty)

    _, tip = groups(obj)
    np.testing.assert_allclose(
        key_data(obj, "Laplace")[tip], before["Basis"][tip] + 2 * LIFT, atol=1e-5
    )
    np.testing.assert_array_equal(key_data(obj, "Bulge"), before["Bulge"])


def test_deform_object_writes_the_key_too(addon):
    obj = make_keyed_strip()
    before = key_data(obj, "Basis")
    api.deform_object(obj, anchors="fixed", handles={"tip": Matrix.Translation(LIFT)}, method="lse")
    _, tip = groups(obj)
    np.testing.assert_allclose(key_data(obj, "Laplace")[tip], before[tip] + LIFT, atol=1e-5)
    np.testing.assert_array_equal(key_data(obj, "Basis"), before)
    api.reset(obj)
    np.testing.assert_allclose(key_data(obj, "Laplace"), before, atol=1e-6)
