"""Refinement when the handles stop: a drag's interactive ARAP shape converged in 1/30 s slices.

    python -m bench.refinement [tube-100k ...] [--steps 24]

The tube (bench/meshes.py) is bent in `steps` interactive deforms, as a drag
runs them (warm-started, ``interactive=True``); then the refinement
(``LaplacianDeformer.refinement``) runs in slices of ``SLICE_SECONDS`` as the
Blender timer runs it (blender/refinement.py). Reported: the refinement's
wall time from the drag's stop to the converged shape (the slices' sum; in
Blender add the settle delay, ``SETTLE_SECONDS``, and the redraws between
slices), the median and the longest slice (the longest the main loop is
blocked), how many slices overran the budget, the longest single piece, the
median and the longest piece of each kind (a shared machine stretches a few
pieces: the medians show what each costs), the slices' count, and the refined
shape's largest vertex distance from the cold converged solve
(``deform(warm_start=False)``) relative to the bounding-box diagonal, with that
solve's time. Like the timer, it takes the solve's latest shape every
``PREVIEW_SECONDS`` of refinement (the Blender layer writes it: the mesh
settles in view), and reports when the shown shape first came within
``CLOSE`` of the diagonal of the refined one. Targets (issue 12, bench/report.py):
the shown shape there within 3 s at 100k, no slice over 1/30 s.
"""

import argparse
import time

import numpy as np

from laplace_addon.blender.refinement import PREVIEW_SECONDS, SETTLE_SECONDS, SLICE_SECONDS
from laplace_addon.core import LaplacianDeformer

from .meshes import TUBE_HEIGHT, rotation_about, tube

# The shown shape counts as there within this fraction of the diagonal (issue 12's
# converged solve: within 0.1% of the reference).
CLOSE = 1e-3
DRAG_STEPS = 24


def drag_targets(case, steps):
    """(steps, h, 3) handle targets along the tube's bend, a fraction of it at a time."""
    top = np.array([0.0, 0.0, TUBE_HEIGHT])
    arc_end = np.array([TUBE_HEIGHT * 2.0 / np.pi, 0.0, TUBE_HEIGHT * 2.0 / np.pi])
    handle = case.vertices[case.handle]
    frames = []
    for fraction in np.arange(1, steps + 1) / steps:
        motion = rotation_about([0.0, 1.0, 0.0], 90.0 * fraction, top, fraction * (arc_end - top))
        frames.append(handle @ motion[:3, :3].T + motion[:3, 3])
    return np.array(frames)


def measure(case, steps):
    deformer = LaplacianDeformer(
        case.vertices, case.triangles, case.fixed, case.handle, drag_model="iterations"
    )
    targets = drag_targets(case, steps)
    drag_seconds = []
    for step_targets in targets:
        start = time.perf_counter()
        deformer.deform(step_targets, interactive=True)
        drag_seconds.append(time.perf_counter() - start)
    refinement = deformer.refinement()
    pieces = []
    step = refinement.step

    def timed_step():
        start = time.perf_counter()
        finished = step()
        pieces.append((time.perf_counter() - start, refinement.last_piece))
        return finished

    refinement.step = timed_step
    slices, shown, shown_at, elapsed = [], [], 0.0, 0.0
    while True:
        start = time.perf_counter()
        finished = refinement.run(SLICE_SECONDS)
        slices.append(time.perf_counter() - start)
        elapsed += slices[-1]
        if finished:
            break
        if elapsed - shown_at >= PREVIEW_SECONDS:
            preview = refinement.take_preview()
            if preview is not None:
                shown_at = elapsed
                shown.append((shown_at, preview))
    refined, stats = refinement.positions, deformer.stats
    shown.append((elapsed, refined))
    close_at = next(
        at
        for at, shape in shown
        if np.linalg.norm(shape - refined, axis=1).max() <= CLOSE * deformer.diagonal
    )
    result = {
        "iterations": stats.iterations,
        "cg_iterations": stats.cg_iterations,
        "result": stats.result,
    }
    start = time.perf_counter()
    cold = deformer.deform(targets[-1], warm_start=False)
    cold_seconds = time.perf_counter() - start
    distance = float(np.linalg.norm(refined - cold, axis=1).max()) / deformer.diagonal
    return {
        "case": case.name,
        "vertices": len(case.vertices),
        "steps": steps,
        "drag_median_s": float(np.median(drag_seconds)),
        "refine_s": elapsed,
        "shown_close_s": float(close_at),
        "previews": len(shown) - 1,
        "slices": len(slices),
        "longest_slice_s": float(max(slices)),
        "median_slice_s": float(np.median(slices)),
        "overrun_slices": sum(length > SLICE_SECONDS for length in slices),
        "longest_piece_s": max(pieces)[0],
        "by_kind": {
            kind: (float(np.median(times)), max(times))
            for kind in sorted({name for _, name in pieces})
            for times in [[seconds for seconds, name in pieces if name == kind]]
        },
        "pieces": len(pieces),
        "cold_converged_s": cold_seconds,
        "distance_from_cold": distance,
        **result,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=["tube-100k"])
    parser.add_argument("--steps", type=int, default=DRAG_STEPS)
    arguments = parser.parse_args(argv)
    for name in arguments.cases:
        if not name.startswith("tube-"):
            raise SystemExit(f"unknown case {name!r}: tube-<k>k")
        row = measure(tube(int(name[5:-1]) * 1000), arguments.steps)
        print(
            f"{row['case']} ({row['vertices']} vertices): drag step {row['drag_median_s']:.3f} s "
            f"(median); refinement {row['refine_s']:.2f} s in {row['slices']} slices "
            f"(+ {SETTLE_SECONDS} s settle; shown within {CLOSE:.1%} of it after "
            f"{row['shown_close_s']:.2f} s, {row['previews']} previews), "
            f"median slice {row['median_slice_s'] * 1000:.1f} ms, "
            f"longest {row['longest_slice_s'] * 1000:.1f} ms "
            f"(budget {SLICE_SECONDS * 1000:.1f}; {row['overrun_slices']} over it), longest piece "
            f"{row['longest_piece_s'] * 1000:.1f} ms of {row['pieces']}; "
            f"{row['iterations']} Newton / {row['cg_iterations']} CG iterations, "
            f"{row['result']}; {row['distance_from_cold']:.1e} of the diagonal from the cold "
            f"converged solve ({row['cold_converged_s']:.2f} s)"
        )
        kinds = ", ".join(
            f"{kind} {median * 1000:.1f} / {longest * 1000:.1f}"
            for kind, (median, longest) in row["by_kind"].items()
        )
        print(f"  pieces of each kind, median / longest (ms): {kinds}")


if __name__ == "__main__":
    main()
