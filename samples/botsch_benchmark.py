"""The Botsch–Sorkine 2008 benchmark: every method on bar, cactus, cylinder and bumpy plane.

    python -m samples.botsch_benchmark ../shared/meshes [--out out/benchmark] [--only bar]

MESHES is the folder with ``obj_from_off/botsch08_<case>.obj`` and
``botsch08_<case>.sel`` / ``.def`` [Botsch and Sorkine, "On Linear Variational
Surface Deformation Methods", TVCG 2008] (third-party files: read from there,
never copied). Each case is deformed with its own selection (region of
interest = labels {1, 2}, anchors = 0, handle = 2) and handle matrix by
``naive``, ``lse`` and ``arap``. Writes ``contact_sheet.png`` (one row per case:
rest, naive, lse, arap), ``benchmark.md`` and ``benchmark.json`` with, per case
and method:

- edge-length distortion: mean and largest |ℓ′/ℓ − 1| over the mesh's edges
  (0 for a rigid motion; stretching and shrinking both count);
- constraint residual: the largest distance of an anchor from rest or a handle
  vertex from its target;
- bind (factorization included) and solve time in seconds.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from laplace_addon.core import LaplacianDeformer
from laplace_addon.io import transforms
from laplace_addon.io.obj_text import read_obj
from laplace_addon.io.selection_files import read_def, read_sel

from . import render

CASES = ("bar", "cactus", "cylinder", "plane")
# Where the camera looks from each case (z up): across the plane each handle moves in.
VIEWS = {"bar": (0, 1, 0), "cactus": (1, 0, 0), "cylinder": (0, 1, 0), "plane": (0.4, 1, -0.5)}
METHODS = ("naive", "lse", "arap")


def edges_of(triangles):
    """The (k, 2) distinct undirected edges of a triangle list."""
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    return np.unique(np.sort(edges, axis=1), axis=0)


def edge_distortion(rest, deformed, edges):
    """(mean, max) of |ℓ′/ℓ − 1| over `edges`."""
    before = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    after = np.linalg.norm(deformed[edges[:, 0]] - deformed[edges[:, 1]], axis=1)
    ratio = np.abs(after / before - 1)
    return float(ratio.mean()), float(ratio.max())


def run_case(meshes, case):
    """Rest mesh, roles, and {method: (positions, row of the table)} for one case."""
    mesh = read_obj(meshes / f"obj_from_off/botsch08_{case}.obj")
    vertices, triangles = mesh.vertices, mesh.triangles()
    selection = read_sel(meshes / f"botsch08_{case}.sel", len(vertices))
    motion = read_def(meshes / f"botsch08_{case}.def")
    targets = transforms.apply_affine(motion, vertices[selection.handle])
    edges = edges_of(triangles)
    results = {}
    for method in METHODS:
        deformer = LaplacianDeformer(
            vertices,
            triangles,
            selection.anchors,
            selection.handle,
            method=method,
            roi=selection.region,
        )
        positions = deformer.deform(targets)
        mean, largest = edge_distortion(vertices, positions, edges)
        stats = deformer.stats
        results[method] = (
            positions,
            {
                "case": case,
                "method": method,
                "vertices": len(vertices),
                "unknowns": stats.unknowns,
                "edge_distortion_mean": mean,
                "edge_distortion_max": largest,
                "max_residual": stats.max_residual,
                "bind_seconds": stats.bind_seconds,
                "solve_seconds": stats.solve_seconds,
                "iterations": stats.iterations,
            },
        )
    return vertices, triangles, selection, results


def render_case(case, vertices, triangles, selection, results, out, size=(360, 360)):
    shapes = {"rest": vertices, **{method: results[method][0] for method in METHODS}}
    return render.shapes_row(
        case, shapes, triangles, selection.anchors, selection.handle, out,
        VIEWS[case], up=(0, 0, 1), size=size,
    )  # fmt: skip


def markdown(rows):
    lines = [
        "| case | method | vertices | edge distortion mean | max | constraint residual "
        "| bind s | solve s | iterations |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {r['case']} | {r['method']} | {r['vertices']:,} | {r['edge_distortion_mean']:.4f} "
        f"| {r['edge_distortion_max']:.3f} | {r['max_residual']:.1e} | {r['bind_seconds']:.3f} "
        f"| {r['solve_seconds']:.3f} | {r['iterations']} |"
        for r in rows
    ]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m samples.botsch_benchmark")
    parser.add_argument("meshes", type=Path, help="folder with the botsch08_* files")
    parser.add_argument("--out", type=Path, default=Path("out/benchmark"), help="output folder")
    parser.add_argument("--only", nargs="+", choices=CASES, help="just these cases")
    arguments = parser.parse_args(argv)
    out = arguments.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    rows, sheet_rows = [], []
    for case in arguments.only or CASES:
        vertices, triangles, selection, results = run_case(arguments.meshes, case)
        rows += [row for _, row in results.values()]
        sheet_rows.append(render_case(case, vertices, triangles, selection, results, out))
    render.contact_sheet(sheet_rows, out / "contact_sheet.png")
    table = markdown(rows)
    (out / "benchmark.md").write_text(table)
    (out / "benchmark.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(table, flush=True)
    print(f"wrote {out / 'contact_sheet.png'}, benchmark.md and benchmark.json", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
