"""``make demo``'s script runs from a clean clone and its pictures show the edit where it is."""

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPOSITORY = Path(__file__).resolve().parents[1]

bpy = pytest.importorskip("bpy", reason="the demo renders with the bpy module")

from samples.render import read_png as pixels  # noqa: E402 (needs bpy, checked above)
from tests.subprocesses import run_python  # noqa: E402

pytestmark = pytest.mark.slow  # renders the demo in a fresh clone


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """Run the demo in a fresh clone of the committed tree, into its own out/ folder."""
    if shutil.which("git") is None or not (REPOSITORY / ".git").exists():
        pytest.skip("the demo test clones the repository, and this is not a git checkout")
    clone = tmp_path_factory.mktemp("clone") / "laplace"
    subprocess.run(["git", "clone", "--quiet", str(REPOSITORY), str(clone)], check=True)
    out = clone / "out" / "demo"
    result = run_python("-m", "samples.demo", "--out", out, cwd=clone, path=None)
    assert result.returncode == 0, result.stderr[-2000:]
    return out, result.stdout


def test_demo_writes_everything_and_says_where(demo):
    out, stdout = demo
    announced = ("before.png", "after.png", "methods.png", "suzanne.obj", "suzanne_arap.obj",
                 "suzanne.blend")  # fmt: skip
    for name in (*announced, "anchors.txt", "handle.txt", "tilt.def", "regions.json"):
        assert (out / name).stat().st_size > 0, name
    for name in announced:
        assert str(out / name) in stdout


def test_pictures_change_where_the_handle_moved_and_not_far_away(demo):
    out, _ = demo
    regions = json.loads((out / "regions.json").read_text())
    before, after = pixels(out / "before.png"), pixels(out / "after.png")
    width, height = regions["size"]
    assert before.shape == after.shape == (height, width, 3)
    for image in (before, after):  # a real render, not a blank frame
        assert image.std() > 0.1
    difference = np.abs(after - before).max(axis=2)
    x0, y0, x1, y1 = regions["handle_after"]
    assert (difference[y0:y1, x0:x1] > 0.1).mean() > 0.2
    # The lower half of the anchored chin, and the frame's bottom rows, stay put.
    x0, y0, x1, y1 = regions["anchors"]
    chin = difference[(y0 + y1) // 2 : y1, x0:x1]
    assert (chin > 0.1).mean() < 0.01
    assert difference[y1 + 5 :].max() < 0.02
    methods = pixels(out / "methods.png")
    width, height = regions["row_size"]
    assert methods.shape == (height, width, 3) and methods.std() > 0.1


def test_the_command_line_made_the_deformed_obj(demo):
    out, _ = demo

    def vertices(name):
        lines = (out / name).read_text().splitlines()
        return np.array([line.split()[1:4] for line in lines if line.startswith("v ")], float)

    rest, deformed = vertices("suzanne.obj"), vertices("suzanne_arap.obj")
    anchors = np.loadtxt(out / "anchors.txt", dtype=np.int64)
    handle = np.loadtxt(out / "handle.txt", dtype=np.int64)
    matrix = np.loadtxt(out / "tilt.def", comments="#")
    np.testing.assert_array_equal(deformed[anchors], rest[anchors])
    expected = rest[handle] @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(deformed[handle], expected, atol=1e-6)
    assert np.linalg.norm(deformed - rest, axis=1).max() > 0.5


BLEND_REPORT = """
import json, sys, bpy
import laplace_addon
laplace_addon.register()
from laplace_addon.blender import mesh_io
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
obj = bpy.data.objects['Suzanne']
settings = obj.laplace_deform
print('REPORT' + json.dumps({
    'live': settings.live, 'bound': settings.is_bound, 'anchor_group': settings.anchor_group,
    'empty': settings.handles[0].empty.name, 'positions': mesh_io.read_positions(obj.data).tolist(),
}))
"""


def test_the_blend_is_bound_live_and_tilted_like_the_pictures(demo):
    out, _ = demo
    result = run_python("-c", BLEND_REPORT, out / "suzanne.blend")
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads(result.stdout.split("REPORT", 1)[1])
    assert report["live"] and report["bound"] and report["anchor_group"] == "anchors"
    assert report["empty"] == "Head"
    lines = (out / "suzanne_arap.obj").read_text().splitlines()
    deformed = np.array([line.split()[1:4] for line in lines if line.startswith("v ")], float)
    # Same edit, solved live in Blender (float32) and by the CLI on the exported OBJ.
    np.testing.assert_allclose(np.array(report["positions"]), deformed, atol=2e-3)
