"""The report's figures: bunny, face and dinosaur, at rest and deformed by naive, lse and arap.

    python -m samples.report_figures ../shared/meshes [--out out/report] [--only bunny]

MESHES is the folder with ``obj_from_off/libigl_bunny.obj``, ``libigl_face.obj``
and ``dinosaur.obj`` (third-party meshes: they are read from there, never
copied). Each mesh stands on its lowest part, which is anchored; its top
(the bunny's ears, the top of the head, the dinosaur's head) is the handle,
turned in the picture plane about the handle's base — a large rotation, where
the report's naive method keeps details in their rest orientation. Writes one
row per mesh (``bunny.png`` …: rest, naive, lse, arap) and all rows in
``report_figures.png``, and prints each method's bind and solve time and
largest constraint residual.
"""

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from laplace_addon.core import LaplacianDeformer
from laplace_addon.io import transforms
from laplace_addon.io.obj_text import read_obj

from . import render

METHODS = ("naive", "lse", "arap")
UP = 1  # these meshes stand along +y


@dataclasses.dataclass
class Figure:
    file: str
    anchor_fraction: float  # lowest part of the height that is anchored
    handle_fraction: float  # highest part of the height that is the handle
    degrees: float  # turn of the handle about the view axis (z)


FIGURES = {
    "bunny": Figure("obj_from_off/libigl_bunny.obj", 0.12, 0.22, -35.0),
    "face": Figure("libigl_face.obj", 0.12, 0.20, 30.0),
    "dinosaur": Figure("dinosaur.obj", 0.06, 0.16, -40.0),
}


def selection(vertices, figure):
    """Anchor and handle indices by height, and the handle's 4 × 4 motion."""
    height = vertices[:, UP]
    low, high = height.min(), height.max()
    anchors = np.flatnonzero(height < low + figure.anchor_fraction * (high - low))
    handle = np.flatnonzero(height > high - figure.handle_fraction * (high - low))
    pivot = vertices[handle].mean(axis=0)
    pivot[UP] = height[handle].min()
    rotation = transforms.rotation(transforms.axis_vector("z"), figure.degrees)
    return anchors, handle, transforms.about(rotation, pivot)


def deform_all(vertices, triangles, anchors, handle, motion):
    """{method: (positions, stats)} for the same edit."""
    targets = transforms.apply_affine(motion, vertices[handle])
    results = {}
    for method in METHODS:
        deformer = LaplacianDeformer(vertices, triangles, anchors, handle, method=method)
        results[method] = (deformer.deform(targets), deformer.stats)
    return results


def render_row(name, vertices, triangles, anchors, handle, results, out, size=(400, 400)):
    """Render rest and each method with one camera that frames them all; returns the paths."""
    shapes = {"rest": vertices, **{method: results[method][0] for method in METHODS}}
    return render.shapes_row(
        name, shapes, triangles, anchors, handle, out, (0, 0, -1), up=(0, 1, 0), size=size
    )


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m samples.report_figures")
    parser.add_argument("meshes", type=Path, help="folder with the bunny, face and dinosaur")
    parser.add_argument("--out", type=Path, default=Path("out/report"), help="output folder")
    parser.add_argument("--only", nargs="+", choices=sorted(FIGURES), help="just these meshes")
    arguments = parser.parse_args(argv)
    out = arguments.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in arguments.only or FIGURES:
        figure = FIGURES[name]
        mesh = read_obj(arguments.meshes / figure.file)
        vertices, triangles = mesh.vertices, mesh.triangles()
        anchors, handle, motion = selection(vertices, figure)
        results = deform_all(vertices, triangles, anchors, handle, motion)
        for method, (_, stats) in results.items():
            print(
                f"{name:>9} {method:>5}: {stats.vertices:,} vertices, bind "
                f"{stats.bind_seconds:.2f} s, solve {stats.solve_seconds:.2f} s, "
                f"{stats.iterations} iterations, residual {stats.max_residual:.1e}",
                flush=True,
            )
        cells = render_row(name, vertices, triangles, anchors, handle, results, out)
        rows.append(cells)
        render.contact_sheet([cells], out / f"{name}.png")
    sheet = render.contact_sheet(rows, out / "report_figures.png")
    print(f"wrote {sheet}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
