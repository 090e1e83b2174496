"""The demo: deform subdivided Suzanne and write pictures, meshes and a .blend to play with.

    make demo                      # or: python -m samples.demo [--out out/demo]

Suzanne's chin is anchored and the top of her skull is a handle tilted by 40°
about a point above the chin. The demo

- renders ``before.png`` (rest; anchors blue, handle orange) and ``after.png``
  (ARAP) with Workbench, headless;
- renders ``methods.png``: rest, ``naive``, ``lse`` and ``arap`` side by side,
  the report's rotation limitation (naive keeps the eyes' details in their rest
  orientation and shears them), how ``lse`` reduces it and ``arap`` removes it;
- exports the rest mesh ``suzanne.obj`` with its ``anchors.txt``,
  ``handle.txt`` and ``tilt.def``, and deforms it with the command line into
  ``suzanne_arap.obj``;
- saves ``suzanne.blend``: the mesh bound to an Empty "Head" (Live on), tilted,
  to rotate further in Blender with the extension installed;
- writes ``regions.json``, the pixel boxes of the handle and anchors in the
  pictures (the demo test checks the pictures against them).
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np

from laplace_addon.blender import mesh_io
from laplace_addon.core import LaplacianDeformer
from laplace_addon.io import transforms
from laplace_addon.io.console import quiet_output

from . import render, scenes

METHODS = ("naive", "lse", "arap")
# Picture sizes: before/after, and the four-up comparison.
SINGLE = (480, 360)
ROW = (1280, 368)


def tilt(positions, degrees):
    """The 4 × 4 tilt of the head: `degrees` about the view axis (y) through the pivot."""
    rotation = transforms.rotation(transforms.axis_vector("y"), degrees)
    return transforms.about(rotation, scenes.suzanne_pivot(positions))


def export_obj(obj, path):
    """Write `obj` alone as OBJ in its own coordinates and vertex order (no axis change)."""
    for other in bpy.context.view_layer.objects:
        other.select_set(other == obj)
    with quiet_output():
        bpy.ops.wm.obj_export(
            filepath=str(path),
            export_selected_objects=True,
            forward_axis="Y",
            up_axis="Z",
            export_materials=False,
            export_uv=False,
            export_normals=False,
        )


def with_positions(obj, positions, x_offset, name):
    copy = obj.copy()
    copy.data = obj.data.copy()
    copy.name = name
    copy.location.x = x_offset
    bpy.context.scene.collection.objects.link(copy)
    mesh_io.write_positions(copy.data, positions)
    return copy


def pictures(out, obj, anchors, handle, results):
    """before.png, after.png and methods.png; returns the regions of the first two."""
    scene = bpy.context.scene
    render.workbench(scene, *SINGLE)
    scene.view_settings.view_transform = "Standard"
    render.color_roles(obj, anchors, handle)
    render.camera(scene, (0.0, -12.0, 0.1), (0.0, 0.0, 0.1), ortho_scale=3.6)
    regions = {
        "handle_before": render.pixel_box(scene, obj, handle),
        "anchors": render.pixel_box(scene, obj, anchors),
    }
    render.render(scene, out / "before.png")
    rest = mesh_io.read_positions(obj.data)
    mesh_io.write_positions(obj.data, results["arap"])
    regions["handle_after"] = render.pixel_box(scene, obj, handle)
    render.render(scene, out / "after.png")
    mesh_io.write_positions(obj.data, rest)

    spacing = 3.6
    copies = [
        with_positions(obj, results[method], spacing * (i + 1), f"Suzanne {method}")
        for i, method in enumerate(METHODS)
    ]
    labels = [
        render.label(scene, name, (spacing * i, 0.0, -1.55))
        for i, name in enumerate(("rest", *METHODS))
    ]
    render.workbench(scene, *ROW)
    middle = spacing * 1.5
    render.camera(scene, (middle, -12.0, 0.05), (middle, 0.0, 0.05), ortho_scale=15.0)
    render.render(scene, out / "methods.png")
    for extra in (*copies, *labels):
        bpy.data.objects.remove(extra)
    return regions


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m samples.demo", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    parser.add_argument("--degrees", type=float, default=40.0, help="head tilt (default 40)")
    parser.add_argument("--levels", type=int, default=2, help="subdivisions of Suzanne (2)")
    arguments = parser.parse_args(argv)
    out = arguments.out.resolve()
    out.mkdir(parents=True, exist_ok=True)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj, anchors, handle = scenes.suzanne_face(arguments.levels)
    rest = mesh_io.read_positions(obj.data)
    triangles = mesh_io.loop_triangles(obj.data)
    motion = tilt(rest, arguments.degrees)
    targets = transforms.apply_affine(motion, rest[handle])
    results, stats = {}, {}
    for method in METHODS:
        deformer = LaplacianDeformer(rest, triangles, anchors, handle, method=method)
        results[method] = deformer.deform(targets)
        stats[method] = deformer.stats
        print(
            f"{method:>5}: bind {deformer.stats.bind_seconds:.2f} s, "
            f"solve {deformer.stats.solve_seconds:.2f} s, {deformer.stats.iterations} iterations",
            flush=True,
        )

    # The same edit through the command line, on the exported file.
    export_obj(obj, out / "suzanne.obj")
    (out / "anchors.txt").write_text("\n".join(map(str, anchors)) + "\n")
    (out / "handle.txt").write_text("\n".join(map(str, handle)) + "\n")
    (out / "tilt.def").write_text(
        "# 4x4 handle transformation matrix\n"
        + "\n".join(" ".join(f"{value:.9f}" for value in row) for row in motion)
        + "\n"
    )
    # As a user types it, in its own process: the samples import io, never the CLI.
    sys.stdout.flush()
    code = subprocess.run(
        [sys.executable, "-m", "laplace_addon", "deform", str(out / "suzanne.obj"),
         "-o", str(out / "suzanne_arap.obj"), "--anchors", str(out / "anchors.txt"),
         "--handle", str(out / "handle.txt"), "--def", str(out / "tilt.def")],
        cwd=Path(__file__).resolve().parents[1],
        check=False,
    ).returncode  # fmt: skip
    if code != 0:
        return code

    regions = pictures(out, obj, anchors, handle, results)
    regions["size"], regions["row_size"] = SINGLE, ROW
    (out / "regions.json").write_text(json.dumps(regions, indent=1) + "\n")

    # A scene to keep playing with: bound, Live, the Empty tilted as in the pictures.
    with quiet_output():
        empty = scenes.rig(obj, scenes.suzanne_pivot(rest), empty_name="Head")
        empty.rotation_euler = (0.0, np.radians(arguments.degrees), 0.0)
        bpy.context.view_layer.update()
        # The update shows the drag's interactive shape; a frame change converges it.
        bpy.context.scene.frame_set(bpy.context.scene.frame_current)
        bpy.ops.wm.save_as_mainfile(filepath=str(out / "suzanne.blend"))

    print(f"\nDemo written to {out}/:")
    for name, what in [
        ("before.png", "rest shape (anchors blue, handle orange)"),
        ("after.png", "after the ARAP deformation"),
        ("methods.png", "rest, naive, lse, arap side by side"),
        ("suzanne.obj", "rest mesh, with anchors.txt, handle.txt, tilt.def"),
        ("suzanne_arap.obj", "deformed by python -m laplace_addon deform"),
        ("suzanne.blend", "open in Blender; rotate the Empty 'Head' (Live is on)"),
    ]:
        print(f"  {out / name}  {what}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
