"""Bind, then move, rotate and scale an Empty: the live handler deforms the mesh."""

import collections
import math

import bpy
import numpy as np
import pytest
from mathutils import Euler, Matrix

from laplace_addon.blender import lifecycle, mesh_io, scheduler

from .conftest import activate, bound_names, make_strip, set_up_handles


def groups(obj):
    return mesh_io.vertex_group_indices(obj, "fixed"), mesh_io.vertex_group_indices(obj, "tip")


def test_moving_the_empty_deforms_live(bound_strip):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    fixed, tip = groups(obj)

    empty.location.z += 1.0
    bpy.context.view_layer.update()

    moved = mesh_io.read_positions(obj.data)
    np.testing.assert_allclose(moved[tip], rest[tip] + [0, 0, 1.0], atol=1e-5)
    np.testing.assert_allclose(moved[fixed], rest[fixed], atol=1e-6)
    middle = np.abs(rest[:, 0]) < 0.2
    assert 0.2 < moved[middle, 2].mean() - rest[middle, 2].mean() < 0.8
    settings = obj.laplace_deform
    assert settings.last_iterations >= 1
    assert settings.max_residual < 1e-5
    assert settings.status == ""


def rotated_about(points, center, matrix3):
    return (points - center) @ np.asarray(matrix3).T + center


def test_rotating_the_empty_turns_the_handle_about_the_empty(bound_strip):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    fixed, tip = groups(obj)
    center = np.array(empty.location)

    empty.rotation_euler = Euler((0.0, np.radians(40.0), 0.0))
    bpy.context.view_layer.update()

    moved = mesh_io.read_positions(obj.data)
    expected = rotated_about(rest[tip], center, Euler((0.0, np.radians(40.0), 0.0)).to_matrix())
    np.testing.assert_allclose(moved[tip], expected, atol=1e-5)
    np.testing.assert_allclose(moved[fixed], rest[fixed], atol=1e-6)


def test_scaling_the_empty_scales_the_handle_about_the_empty(bound_strip):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    _, tip = groups(obj)
    center = np.array(empty.location)

    empty.scale = (1.0, 2.0, 2.0)
    bpy.context.view_layer.update()

    moved = mesh_io.read_positions(obj.data)
    np.testing.assert_allclose(
        moved[tip], rotated_about(rest[tip], center, np.diag([1, 2, 2])), atol=1e-5
    )


def test_updates_without_motion_do_not_solve(bound_strip):
    obj, empty = bound_strip
    empty.location.z += 0.5
    bpy.context.view_layer.update()
    calls = _deform_calls(obj)

    obj.location.x += 0.0  # tags the object: an update that changes nothing
    bpy.context.view_layer.update()
    assert _deform_calls(obj) == calls
    # A frame change solves once more, to converge the drag's interactive shape; then
    # nothing moved and nothing is solved again.
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    assert _deform_calls(obj) == calls + 1
    obj.location.x += 0.0
    bpy.context.view_layer.update()
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    assert _deform_calls(obj) == calls + 1


def _deform_calls(obj):
    from laplace_addon.blender import session

    binding = session.lookup(obj, mesh_io.topology_signature(obj.data))
    return binding.deformer.stats.deform_calls


def test_live_off_leaves_the_mesh_alone(bound_strip):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    obj.laplace_deform.live = False

    empty.location.z += 1.0
    bpy.context.view_layer.update()

    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), rest)


def test_turning_live_back_on_catches_up_with_an_empty_moved_meanwhile(bound_strip):
    # The change tags nothing for the depsgraph: an update alone does not solve.
    # Interactive Blender then delivers the message-bus notification, which the
    # background cannot, so it is called here as Blender would.
    from laplace_addon.blender import handlers

    obj, empty = bound_strip
    _, tip = groups(obj)
    rest = mesh_io.read_positions(obj.data)
    obj.laplace_deform.live = False
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    obj.laplace_deform.live = True
    bpy.context.view_layer.update()
    assert np.array_equal(mesh_io.read_positions(obj.data), rest)

    handlers.on_live_switched()

    lift = mesh_io.read_positions(obj.data)[tip] - rest[tip]
    np.testing.assert_allclose(lift, np.tile([0.0, 0.0, 1.0], (len(tip), 1)), atol=1e-5)


def test_non_identity_mesh_and_empty_transforms(addon):
    obj = make_strip()
    obj.matrix_world = (
        Matrix.Translation((3.0, -1.0, 2.0))
        @ Euler((0.3, -0.2, 0.9)).to_matrix().to_4x4()
        @ Matrix.Diagonal((2.0, 2.0, 2.0, 1.0))
    )
    bpy.context.view_layer.update()
    empty = set_up_handles(obj)
    # The Empty hangs below a rotated parent, so its world matrix is a product too.
    parent = bpy.data.objects.new("Rig", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.matrix_world = (
        Matrix.Translation((0.0, 5.0, 0.0)) @ Euler((0.0, 0.0, 0.7)).to_matrix().to_4x4()
    )
    bpy.context.view_layer.update()
    world = empty.matrix_world.copy()
    empty.parent = parent
    empty.matrix_world = world
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    rest = mesh_io.read_positions(obj.data)
    fixed, tip = groups(obj)

    # Move the Empty by 1 along world z: the tip's local motion is W⁻¹ applied to it.
    empty.matrix_world = Matrix.Translation((0.0, 0.0, 1.0)) @ empty.matrix_world
    bpy.context.view_layer.update()

    linear = np.array(obj.matrix_world.to_3x3())
    expected = rest[tip] + np.linalg.solve(linear, [0.0, 0.0, 1.0])
    moved = mesh_io.read_positions(obj.data)
    np.testing.assert_allclose(moved[tip], expected, atol=1e-5)
    np.testing.assert_allclose(moved[fixed], rest[fixed], atol=1e-6)

    # Moving the mesh object and its Empty together changes nothing in local space.
    shape = mesh_io.read_positions(obj.data)
    offset = Matrix.Translation((-4.0, 2.0, 1.0))
    obj.matrix_world = offset @ obj.matrix_world
    parent.matrix_world = offset @ parent.matrix_world
    bpy.context.view_layer.update()
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), shape, atol=1e-5)


def test_keyframed_empty_deforms_across_frames(bound_strip):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    _, tip = groups(obj)
    scene = bpy.context.scene
    start = empty.location.copy()
    empty.keyframe_insert("location", frame=1)
    empty.location.z += 2.0
    empty.keyframe_insert("location", frame=11)
    empty.location = start

    scene.frame_set(11)
    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[tip], rest[tip] + [0, 0, 2.0], atol=1e-5
    )
    scene.frame_set(6)
    halfway = mesh_io.read_positions(obj.data)[tip, 2] - rest[tip, 2]
    assert 0.5 < halfway.mean() < 1.5
    scene.frame_set(1)
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-5)


def test_save_reopen_and_move_again_rebinds_from_the_file(bound_strip, tmp_path):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    _, tip = groups(obj)
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    deformed = mesh_io.read_positions(obj.data)
    path = str(tmp_path / "live.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)

    bpy.ops.wm.open_mainfile(filepath=path)

    assert bound_names() == set()  # dropped on load
    obj, empty = bpy.data.objects["Strip"], bpy.data.objects["Strip tip"]
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), deformed, atol=1e-6)
    assert obj.laplace_deform.is_bound and obj.laplace_deform.handles[0].empty == empty

    empty.location.z += 1.0
    bpy.context.view_layer.update()

    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[tip], rest[tip] + [0, 0, 2.0], atol=1e-5
    )
    assert bound_names() == {"Strip"}


def test_undo_after_a_live_move_gives_back_the_previous_shape(bound_strip):
    obj, empty = bound_strip
    rest = mesh_io.read_positions(obj.data)
    bpy.ops.ed.undo_push(message="bound")
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    assert not np.allclose(mesh_io.read_positions(obj.data), rest)
    bpy.ops.ed.undo_push(message="moved")

    bpy.ops.ed.undo()
    bpy.context.view_layer.update()

    obj, empty = bpy.data.objects["Strip"], bpy.data.objects["Strip tip"]
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-6)
    # And it is still live: the rebound object follows the next move.
    _, tip = groups(obj)
    empty.location.z += 0.5
    bpy.context.view_layer.update()
    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[tip], rest[tip] + [0, 0, 0.5], atol=1e-5
    )


def test_animation_render_uses_each_frames_shape(bound_strip, tmp_path):
    """As `blender -b file.blend -a` does: every rendered frame shows that frame's deformation."""
    _, empty = bound_strip
    scene = bpy.context.scene
    empty.keyframe_insert("location", frame=1)
    empty.location.z += 2.0
    empty.keyframe_insert("location", frame=3)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.location, camera.rotation_euler = (0.0, -12.0, 1.0), (np.pi / 2, 0.0, 0.0)
    scene.camera = camera
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = 48, 32
    scene.render.image_settings.file_format = "PNG"
    scene.frame_start, scene.frame_end = 1, 3
    scene.render.filepath = str(tmp_path / "frame_")

    bpy.ops.render.render(animation=True)
    scene.frame_set(2)
    scene.render.filepath = str(tmp_path / "still_2.png")
    bpy.ops.render.render(write_still=True)

    def pixels(name):
        image = bpy.data.images.load(str(tmp_path / name))
        values = np.empty(len(image.pixels), dtype=np.float32)
        image.pixels.foreach_get(values)
        return values

    still = pixels("still_2.png")
    np.testing.assert_array_equal(pixels("frame_0002.png"), still)
    assert np.abs(pixels("frame_0001.png") - still).max() > 0.5
    assert np.abs(pixels("frame_0003.png") - still).max() > 0.5


def test_changing_the_method_while_bound_applies_at_the_next_update(bound_strip):
    obj, empty = bound_strip
    empty.rotation_euler = Euler((0.0, np.radians(60.0), 0.0))
    bpy.context.view_layer.update()
    with_arap = mesh_io.read_positions(obj.data)

    # Python-defined properties do not tag the depsgraph, so the change shows at the
    # next update of the scene (here a frame change; in the UI any edit or handle move).
    obj.laplace_deform.method = "naive"
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)

    from laplace_addon.blender import session

    binding = session.lookup(obj, mesh_io.topology_signature(obj.data))
    assert binding.deformer.method == "naive"
    with_naive = mesh_io.read_positions(obj.data)
    assert np.abs(with_naive - with_arap).max() > 0.05
    _, tip = groups(obj)
    np.testing.assert_allclose(with_naive[tip], with_arap[tip], atol=1e-5)  # same handle targets


def test_changing_keep_negative_weights_while_bound_applies_at_the_next_update(bound_strip):
    from laplace_addon.blender import session

    obj, _ = bound_strip
    assert not session.lookup_any(obj).deformer.keep_negative_weights

    obj.laplace_deform.keep_negative_weights = True
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)

    assert session.lookup_any(obj).deformer.keep_negative_weights


def test_region_of_interest_limits_the_live_solve(addon):
    obj = make_strip()
    empty = set_up_handles(obj)
    rest = mesh_io.read_positions(obj.data)
    near_tip = np.flatnonzero(rest[:, 0] > 0.5)
    mesh_io.set_vertex_group(obj, "near tip", near_tip)
    obj.laplace_deform.roi_group = "near tip"
    activate(obj)
    bpy.ops.laplace.bind()

    empty.location.z += 1.0
    bpy.context.view_layer.update()

    moved = mesh_io.read_positions(obj.data)
    outside = np.ones(len(rest), dtype=bool)
    outside[near_tip] = False
    np.testing.assert_array_equal(moved[outside], rest[outside])
    assert np.abs(moved[near_tip] - rest[near_tip]).max() > 0.5


def test_live_deform_keeps_faces_uvs_and_attributes(bound_strip):
    obj, empty = bound_strip
    mesh = obj.data
    if not mesh.uv_layers:
        mesh.uv_layers.new(name="UVMap")
    uvs_before = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    mesh.uv_layers[0].data.foreach_get("uv", uvs_before)
    faces_before = [len(mesh.polygons), len(mesh.edges), len(mesh.loops)]
    sizes_before = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes_before)

    empty.location.z += 1.0
    bpy.context.view_layer.update()

    uvs_after = np.empty_like(uvs_before)
    mesh.uv_layers[0].data.foreach_get("uv", uvs_after)
    sizes_after = np.empty_like(sizes_before)
    mesh.polygons.foreach_get("loop_total", sizes_after)
    assert [len(mesh.polygons), len(mesh.edges), len(mesh.loops)] == faces_before
    assert np.all(sizes_after == 4)  # still quads: solved on triangles, written to the quads
    np.testing.assert_array_equal(sizes_after, sizes_before)
    np.testing.assert_array_equal(uvs_after, uvs_before)


def test_live_updates_trust_the_topology_until_a_foreign_geometry_change(bound_strip, monkeypatch):
    obj, empty = bound_strip
    hashed = []
    signature = mesh_io.topology_signature
    monkeypatch.setattr(
        mesh_io, "topology_signature", lambda mesh: hashed.append(mesh.name) or signature(mesh)
    )
    for _ in range(3):
        empty.location.z += 0.2
        bpy.context.view_layer.update()  # the handler solves and writes
        bpy.context.view_layer.update()  # as the next redraw would
    # Bind's own write of the rest shape came as a geometry update: one check,
    # then none, because the handler's writes change no topology.
    assert hashed == [obj.data.name]
    hashed.clear()

    # Someone else turns one face's corners: the same counts, another topology.
    face = obj.data.polygons[0]
    face.vertices = list(face.vertices)[1:] + list(face.vertices)[:1]
    obj.data.update()
    bpy.context.view_layer.update()
    before = mesh_io.read_positions(obj.data)
    empty.location.z += 0.2
    bpy.context.view_layer.update()
    assert hashed and hashed[0] == obj.data.name  # checked again, so the edit is caught
    assert "changed since its rest shape was stored" in obj.laplace_deform.status
    assert np.array_equal(mesh_io.read_positions(obj.data), before)


def count_calls(monkeypatch, module, names):
    """A Counter of the calls to `module`'s functions `names` from now on."""
    calls = collections.Counter()

    def counting(name, original):
        def counted(*args, **kwargs):
            calls[name] += 1
            return original(*args, **kwargs)

        return counted

    for name in names:
        monkeypatch.setattr(module, name, counting(name, getattr(module, name)))
    return calls


@pytest.mark.parametrize("cause", ["load", "settings change"])
def test_a_rebind_reads_and_signs_the_positions_once(bound_strip, monkeypatch, cause):
    from laplace_addon.blender import lifecycle, session

    obj, _ = bound_strip
    bpy.context.view_layer.update()  # bind's write arrives: the topology is no longer trusted
    if cause == "load":
        session.clear()  # as loading the file, undo and redo do
    else:
        obj.laplace_deform.method = "naive"
    calls = count_calls(
        monkeypatch, mesh_io, ["read_positions", "positions_signature", "topology_signature"]
    )

    rebuilt = lifecycle.current_binding(obj)

    assert calls == {"read_positions": 1, "positions_signature": 1, "topology_signature": 1}
    assert rebuilt.deformer.method == obj.laplace_deform.method
    # And the rebuilt binding's topology is trusted: the next update checks nothing again.
    calls.clear()
    assert lifecycle.current_binding(obj) is rebuilt
    assert calls == {}


@pytest.mark.parametrize("method", ["naive", "lse"])
def test_linear_methods_follow_the_empty_through_precomputed_responses(addon, method):
    from laplace_addon.blender import session

    obj = make_strip()
    empty = set_up_handles(obj, method=method)
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    deformer = session.lookup_any(obj).deformer
    assert deformer.stats.affine_responses > 0
    empty.rotation_euler = Euler((0.3, 0.0, 0.4))
    empty.location.z += 0.5
    bpy.context.view_layer.update()

    _, tip = groups(obj)
    rest = deformer.rest
    matrix = np.array(empty.matrix_world) @ np.linalg.inv(np.array(obj.matrix_world))
    centroid = rest[tip].mean(axis=0)
    expected = deformer.deform(
        (rest[tip] - centroid) @ matrix[:3, :3].T + np.array(empty.location), warm_start=False
    )
    assert np.abs(mesh_io.read_positions(obj.data) - expected).max() <= 1e-5


def test_a_drag_shows_the_interactive_shape_and_a_frame_the_converged_one(bound_strip, monkeypatch):
    monkeypatch.setattr(scheduler, "interactive", lambda: True)  # a drag in a window
    monkeypatch.setattr(scheduler, "FRAME_BUDGET_SECONDS", math.inf)  # solved in the handler
    obj, empty = bound_strip
    scene = bpy.context.scene
    stats = lifecycle.current_binding(obj).deformer.stats
    empty.rotation_euler = Euler((0.0, np.radians(80.0), 0.0))
    empty.location.z += 1.0
    empty.keyframe_insert("rotation_euler", frame=4)
    empty.keyframe_insert("location", frame=4)
    shapes = []
    for lift in (0.5, -1.5):
        empty.location.z += lift  # a drag away from the keyed pose
        bpy.context.view_layer.update()
        assert stats.result == "interactive"
        scene.frame_set(4)
        assert stats.result == "converged" and stats.converged
        shapes.append(mesh_io.read_positions(obj.data))
    # The frame's shape does not depend on the drags before it.
    np.testing.assert_array_equal(shapes[0], shapes[1])


def test_scripts_and_background_blender_keep_converged_shapes(bound_strip):
    """Without a window nothing refines later, so an update solves to convergence."""
    obj, empty = bound_strip
    stats = lifecycle.current_binding(obj).deformer.stats
    empty.rotation_euler = Euler((0.0, np.radians(60.0), 0.0))
    empty.location.z += 0.8
    bpy.context.view_layer.update()
    assert stats.result == "converged" and stats.converged
    shown = mesh_io.read_positions(obj.data)
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)  # cold, converged
    tolerance = obj.laplace_deform.tolerance * lifecycle.current_binding(obj).deformer.diagonal
    framed = mesh_io.read_positions(obj.data)
    assert np.abs(framed - shown).max() <= 10 * tolerance
    # Another history of script updates to the same pose: the frame's mesh is the same.
    empty.location.z += 0.7
    bpy.context.view_layer.update()
    empty.location.z -= 0.7
    bpy.context.view_layer.update()
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    # Solved cold again: only the Empty's float32 pose may differ by a rounding.
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), framed, rtol=0, atol=1e-6)
