"""The sample scenes build from Blender's own meshes, bound and live; the batch script plays one."""

import json
from pathlib import Path

import numpy as np
import pytest

from tests.subprocesses import run_python

REPOSITORY = Path(__file__).resolve().parents[1]

pytest.importorskip("bpy", reason="the samples build scenes with the bpy module")

INSPECT = """
import json, sys, bpy
import laplace_addon
laplace_addon.register()
from laplace_addon.blender import mesh_io
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
report = {}
for obj in bpy.data.objects:
    if obj.type != 'MESH' or not obj.laplace_deform.handles:
        continue
    settings = obj.laplace_deform
    report[obj.name] = {
        'anchor_group': settings.anchor_group, 'live': settings.live,
        'is_bound': settings.is_bound, 'method': settings.method,
        'handles': [(h.vertex_group, h.empty.name if h.empty else None, list(h.empty.keys()))
                    for h in settings.handles],
        'anchors': len(mesh_io.vertex_group_indices(obj, 'anchors')),
        'handle': len(mesh_io.vertex_group_indices(obj, 'handle')),
        'vertices': len(obj.data.vertices),
        'camera': bpy.context.scene.camera is not None,
    }
print('REPORT' + json.dumps(report))
"""


def run(*arguments):
    result = run_python(*arguments)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("samples")
    run("-m", "samples.build_scenes", "--out", out)
    return out


@pytest.mark.parametrize(
    ("name", "empty"), [("suzanne_face", "Head"), ("twist_bar", "Twist"), ("bumpy_plane", "Lift")]
)
def test_scene_is_ready_to_play(built, name, empty):
    stdout = run("-c", INSPECT, built / f"{name}.blend")
    report = json.loads(stdout.split("REPORT", 1)[1])
    (settings,) = report.values()
    assert settings["anchor_group"] == "anchors" and settings["live"] and settings["is_bound"]
    assert settings["handles"] == [["handle", empty, ["laplace_sample_motion"]]]
    assert settings["anchors"] > 0 and settings["handle"] > 0 and settings["camera"]
    assert settings["anchors"] + settings["handle"] < settings["vertices"]


def obj_vertices(path):
    lines = Path(path).read_text().splitlines()
    return np.array([line.split()[1:4] for line in lines if line.startswith("v ")], float)


def test_batch_script_twists_the_bar_with_keyframed_handle(built, tmp_path):
    frames = tmp_path / "frames"
    stdout = run("samples/animate.py", built / "twist_bar.blend", frames, "--frames", "4")
    assert "4 frames in" in stdout
    assert (frames / "animated.blend").is_file()
    rest = obj_vertices(frames / "frame_0001.obj")
    last = obj_vertices(frames / "frame_0004.obj")
    steps = [obj_vertices(frames / f"frame_{n:04d}.obj") for n in (2, 3)]
    bottom, top = rest[:, 2] < -1.99, rest[:, 2] > 1.99
    np.testing.assert_allclose(last[bottom], rest[bottom], atol=1e-6)
    angle = np.radians(170.0)
    turn = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    np.testing.assert_allclose(last[top, :2], rest[top, :2] @ turn.T, atol=1e-5)

    def twist_at_middle(shape):
        middle = np.abs(rest[:, 2]) < 0.02
        turned = np.arctan2(shape[middle, 1], shape[middle, 0])
        change = turned - np.arctan2(rest[middle, 1], rest[middle, 0])
        return np.degrees(np.mean((change + np.pi) % (2 * np.pi) - np.pi))

    # Keyframes interpolate smoothly: the middle turns progressively, to about half the twist.
    twists = [twist_at_middle(shape) for shape in (*steps, last)]
    assert twists == sorted(twists) and twists[0] > 1
    assert twists[-1] == pytest.approx(85.0, abs=5.0)
