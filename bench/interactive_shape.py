"""ARAP's interactive shape: a drag's shape against the converged one, in distance and energy.

    python -m bench.interactive_shape [tube-20k bar cactus cylinder plane igea ...]
        [--drag-model iterations subspace]

Each case is dragged as the viewport drags it: its handle's motion in DRAG_STEPS
evenly spaced poses (the rotation about the handle's centroid by an even share of
its angle, the centroid moved an even share of the way), each solved by
``deform(targets, interactive=True)`` warm from the one before. At the last pose
the interactive shape is compared with the converged one (``deform(targets)``
from it): the largest vertex distance over the bounding-box diagonal, and the
ARAP energy of each, both evaluated with their rotations refined to rounding
(the interactive solve's one-Newton-step local step overestimates it), as E/E*.

Issue 12's targets: the interactive shape at least as close to the converged one
as the 10-iteration solve (which the interactive solve is today), and E/E* ≤ 1.5,
on the tubes, igea's edit and the four Botsch–Sorkine cases (their .sel's
anchors fixed, the handle moved by the .def's rotation and translation).
"""

import argparse
import time

import numpy as np

from laplace_addon.core import LaplacianDeformer
from laplace_addon.core.rotations import rotation_from_vector, vector_from_rotation
from laplace_addon.io import transforms

from . import convergence, meshes

DRAG_STEPS = 24
# The two models compared ("auto" is one of them, by the mesh's size).
DRAG_MODELS = ("iterations", "subspace")
BOTSCH_SORKINE = ("bar", "cactus", "cylinder", "plane")
# The local step's rotations refined to this step (rad): the energy to rounding.
_EXACT_ROTATIONS = 1e-12


def botsch_sorkine(name):
    """botsch08_<name> as a case (its anchors fixed, its handle moved by the .def), or None."""
    loaded = convergence.model(name)
    if loaded is None:
        return None
    vertices, triangles, status, motion = loaded
    diagonal = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    return meshes.Case(
        name=name,
        vertices=vertices,
        triangles=triangles,
        fixed=np.flatnonzero(status == 0),
        handle=np.flatnonzero(status == 2),
        motion=motion,
        scale=diagonal,
        spec={"kind": "botsch-sorkine", "name": name},
    )


def cases(names):
    """The named cases: tube-<k>k, igea, or a Botsch–Sorkine model; absent files are skipped."""
    for name in names:
        if name.startswith("tube-"):
            yield meshes.tube(int(name[5:-1]) * 1000)
        elif name == "igea":
            path = meshes.SHARED_MESHES / "igea.ply"
            if path.exists():
                yield meshes.scan(path, "igea")
        elif name in BOTSCH_SORKINE:
            case = botsch_sorkine(name)
            if case is not None:
                yield case
        else:
            raise SystemExit(f"unknown case {name!r}: tube-<k>k, igea or one of {BOTSCH_SORKINE}")


def poses(case, steps=DRAG_STEPS):
    """The (h, 3) handle targets of each of a drag's `steps` poses, the last the motion's."""
    rest = case.vertices[case.handle]
    center = rest.mean(axis=0)
    turn = vector_from_rotation(case.motion[None, :3, :3])[0]
    shift = transforms.apply_affine(case.motion, center[None])[0] - center
    for step in range(1, steps + 1):
        share = step / steps
        rotation = rotation_from_vector((share * turn)[None])[0]
        yield (rest - center) @ rotation.T + center + share * shift


def exact_energy(deformer, targets):
    """The ARAP energy (deformer units) of the deformer's last result, rotations to rounding."""
    solver = deformer._solver
    displacement, rotations = solver.previous
    local_targets = (targets - deformer._origin) / deformer._unit
    return solver._local_step(local_targets, displacement, rotations, _EXACT_ROTATIONS)[1]


def measure(case, steps=DRAG_STEPS, drag_model="iterations"):
    """The drag's interactive shape against the converged one at its last pose.

    `drag_model` is the deformer's option: what an interactive deform runs.

    Returns a dict: case, vertices, steps, step_median_s (an interactive step's
    median time), distance (largest vertex distance / diagonal), energy_ratio
    (E/E*), result (the interactive solve's ``stats.result``).
    """
    deformer = LaplacianDeformer(
        case.vertices, case.triangles, case.fixed, case.handle, drag_model=drag_model
    )
    deformer.prepare_drag()  # as the extension's Bind does: not in the first step's time
    seconds = []
    for targets in poses(case, steps):
        start = time.perf_counter()
        interactive = deformer.deform(targets, interactive=True)
        seconds.append(time.perf_counter() - start)
    result = deformer.stats.result
    interactive_energy = exact_energy(deformer, targets)
    converged = deformer.deform(targets)
    converged_energy = exact_energy(deformer, targets)
    distance = np.linalg.norm(interactive - converged, axis=1).max() / deformer.diagonal
    return {
        "case": case.name,
        "vertices": len(case.vertices),
        "steps": steps,
        "step_median_s": float(np.median(seconds)),
        "distance": float(distance),
        "energy_ratio": float(interactive_energy / converged_energy),
        "result": result,
        "drag_model": drag_model,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=["tube-50k", "tube-100k", *BOTSCH_SORKINE])
    parser.add_argument("--steps", type=int, default=DRAG_STEPS)
    parser.add_argument("--drag-model", nargs="+", default=["iterations"], choices=DRAG_MODELS)
    args = parser.parse_args(argv)
    print(f"{'case':<12} {'model':<11} {'vertices':>9} {'step':>9} {'distance':>9} {'E/E*':>7}")
    for case in cases(args.cases):
        for drag_model in args.drag_model:
            row = measure(case, args.steps, drag_model)
            print(
                f"{row['case']:<12} {drag_model:<11} {row['vertices']:>9,} "
                f"{1000 * row['step_median_s']:>7.1f}ms "
                f"{100 * row['distance']:>8.3f}% {row['energy_ratio']:>7.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
