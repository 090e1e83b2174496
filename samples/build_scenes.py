"""Build the sample scenes: ready-to-play ``.blend`` files from meshes Blender ships.

    blender -b --python samples/build_scenes.py -- [--out out/samples] [--only twist_bar ...]
    python -m samples.build_scenes [--out out/samples] [--only twist_bar ...]   # bpy module

A ``.blend`` opens in the Blender that wrote it and later ones, never in an
earlier one: built by the ``bpy`` module of the test venv (5.0), the files do
not open in Blender 4.2 or 4.3. Built inside your own Blender, they do; with
the extension installed and enabled there, that Blender's copy binds them
(with its CHOLMOD wheel), else the checkout's add-on is registered for the run.
Each scene starts from an empty file (``read_homefile(use_empty=True,
use_factory_startup=True)``): ``read_factory_settings`` would also reset the
preferences, disabling the installed extension for the rest of the session
(Blender then deletes its wheels until the next start, and binds with the
checkout's add-on and SuperLU).

Each scene has a mesh with vertex groups ``anchors`` and ``handle``, the handle
bound to an Empty (Live on), a camera and Workbench render settings. Open one
in Blender with the extension installed and move, rotate or scale the Empty.
Each Empty also stores its sample motion (custom property
``laplace_sample_motion``: a target location, rotation and scale) for
``samples/animate.py``, which keyframes it and plays the scene in batch.

- ``suzanne_face.blend`` — Suzanne, subdivided; the chin fixed, tilt the skull
  with the Empty "Head" (motion: 40° about y).
- ``twist_bar.blend`` — a 4-unit bar of quads; the bottom end fixed, twist the
  top with "Twist" (motion: 170° about z; at exactly 180° the handle's target
  is the same for either direction of twist).
- ``bumpy_plane.blend`` — a plane covered in bumps; the border fixed, lift the
  centre with "Lift" (motion: 0.8 up): the bumps must ride the slope unchanged.
"""

import argparse
import sys
from pathlib import Path

if __name__ == "__main__" and not __package__:
    # Run by path (blender -b --python samples/build_scenes.py): run it as the
    # module of the checkout it is in, whose packages then import as usual.
    import runpy

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    runpy.run_module("samples.build_scenes", run_name="__main__", alter_sys=True)
    raise SystemExit(0)

import bpy
import numpy as np

from laplace_addon.blender import mesh_io

from . import render, scenes

MOTION_PROPERTY = "laplace_sample_motion"


def _motion(empty, location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0), scale=1.0):
    """Record the sample motion, relative to the Empty's bind transform, on the Empty."""
    empty[MOTION_PROPERTY] = {
        "location": [float(value) for value in location],
        "rotation_euler": [float(value) for value in rotation],
        "scale": float(scale),
    }


def suzanne_face():
    obj, anchors, handle = scenes.suzanne_face()
    rest = mesh_io.read_positions(obj.data)
    empty = scenes.rig(obj, scenes.suzanne_pivot(rest), empty_name="Head")
    _motion(empty, rotation=(0.0, np.radians(40.0), 0.0))
    return obj, anchors, handle, ((0.0, -12.0, 0.1), (0.0, 0.0, 0.1), 4.2)


def twist_bar():
    obj, anchors, handle = scenes.twist_bar()
    rest = mesh_io.read_positions(obj.data)
    empty = scenes.rig(obj, rest[handle].mean(axis=0), empty_name="Twist")
    _motion(empty, rotation=(0.0, 0.0, np.radians(170.0)))
    return obj, anchors, handle, ((6.0, -6.0, 1.5), (0.0, 0.0, 0.0), 6.0)


def bumpy_plane():
    obj, anchors, handle = scenes.bumpy_plane()
    rest = mesh_io.read_positions(obj.data)
    empty = scenes.rig(obj, rest[handle].mean(axis=0), empty_name="Lift")
    _motion(empty, location=(0.0, 0.0, 0.8))
    return obj, anchors, handle, ((0.0, -7.0, 3.5), (0.0, 0.0, 0.2), 5.5)


SCENES = {"suzanne_face": suzanne_face, "twist_bar": twist_bar, "bumpy_plane": bumpy_plane}


def build(name, out):
    """Build scene `name` in a fresh empty file and save it as ``out/name.blend``."""
    # Not read_factory_settings: see the module docstring.
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    obj, anchors, handle, (location, target, ortho_scale) = SCENES[name]()
    scene = bpy.context.scene
    render.workbench(scene, 640, 480)
    scene.view_settings.view_transform = "Standard"
    render.color_roles(obj, anchors, handle)
    render.camera(scene, location, target, ortho_scale=ortho_scale)
    scene.frame_start, scene.frame_end = 1, 24
    path = out / f"{name}.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def main(argv=None):
    if argv is None:  # inside Blender the script's own arguments come after "--"
        argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser(prog="samples/build_scenes.py")
    parser.add_argument("--out", type=Path, default=Path("out/samples"), help="output folder")
    parser.add_argument("--only", nargs="+", choices=sorted(SCENES), help="build only these")
    arguments = parser.parse_args(argv)
    arguments.out.mkdir(parents=True, exist_ok=True)
    for name in arguments.only or SCENES:
        print(build(name, arguments.out.resolve()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
