"""ARAP to convergence: distance from a 1000-iteration reference against time, per scheme.

    python -m bench.arap_convergence [tube-50k tube-100k armadillo] [--tolerances 1e-5]

Cases: the tube bend (bench/meshes.py) and a held-out-style scan with free limbs,
libigl's armadillo (``armadillo``; ``armadillo-15k``: Dennis Stein's), its feet (the
lowest 5%) fixed and its head (the highest 5%) turned 45° (``meshes.scan``; skipped
when ../shared is absent). The reference is 1000 L-BFGS-accelerated local/global
iterations (memory 5) from the harmonic first guess, cached in REFERENCES. Schemes,
all cold from the harmonic first guess:

- ``lbfgs m=M``: L-BFGS-accelerated local/global iterations with M pairs, a fixed count;
- ``newton``: the converged solve (L-BFGS while it gains, then trust-region
  Newton–CG, arap_newton.py) to the step tolerance, as ``deform`` runs it.

The budget is the time of 30 warm L-BFGS iterations (memory 5), measured just before
and after each scheme (their mean). ``solves`` counts back-substitutions: one per
L-BFGS iteration; one per Newton iteration and per CG iteration (each of which also
takes a Hessian product, about a local step). Distances are the largest vertex
distance from the reference relative to the bounding-box diagonal; energies
relative to the reference's.
"""

import argparse
import pathlib
import time

import numpy as np

from laplace_addon.core import LaplacianDeformer
from laplace_addon.core.pieces import finished

from .meshes import SHARED_MESHES, scan, tube

REFERENCE_ITERATIONS = 1000
REFERENCES = pathlib.Path("/tmp/laplace-arap-references-v2")
SCANS = {"armadillo": "libigl_armadillo.obj", "armadillo-15k": "odedstein_armadillo.obj"}


def cases(names):
    for name in names:
        if name.startswith("tube-"):
            yield tube(int(name[5:-1]) * 1000)
        elif name in SCANS:
            path = SHARED_MESHES / SCANS[name]
            if path.exists():
                yield scan(path, name)
            else:
                print(f"{name}: skipped, {path} is absent")
        else:
            raise SystemExit(f"unknown case {name!r}: tube-<k>k or one of {', '.join(SCANS)}")


class Runner:
    """One bound deformer and the schemes run on its solver, in its frame."""

    def __init__(self, case):
        self.case = case
        # The deformer's own options are the product's defaults (converged_solve
        # measures the default rule); the schemes pass their tolerances.
        self.deformer = LaplacianDeformer(
            case.vertices,
            case.triangles,
            case.fixed,
            case.handle,
            drag_model="iterations",  # the converged solve only: no reduced model to build
        )
        self.solver = self.deformer._solver
        self.local_targets = (case.targets - self.deformer._origin) / self.deformer._unit

    def positions(self, displacement):
        deformer = self.deformer
        positions = deformer.rest.copy()
        positions[deformer.handles] = self.case.targets
        positions[deformer.unknown] += deformer._unit * displacement
        return positions

    def lbfgs(self, iterations, memory=5, warm=False):
        """(positions, energy, iterations taken, seconds) after `iterations` L-BFGS iterations."""
        start = time.perf_counter()
        state = self.solver._start(self.local_targets, warm)
        displacement, rotations, history = finished(self.solver._lbfgs(state, iterations, memory))
        seconds = time.perf_counter() - start
        self.solver.previous = (displacement, rotations)
        return self.positions(displacement), history[-1], len(history) - 1, seconds

    def newton(self, tolerance):
        start = time.perf_counter()
        state = self.solver._start(self.local_targets, False)
        result = finished(self.solver._converging(state, self.solver.hessian, tolerance))
        seconds = time.perf_counter() - start
        return self.positions(result.displacement), result, seconds


def reference(runner):
    case = runner.case
    path = REFERENCES / f"{case.name}-{len(case.vertices)}.npy"
    if path.exists():
        energy_path = path.with_suffix(".energy.npy")
        return np.load(path), float(np.load(energy_path))
    positions, energy, *_ = runner.lbfgs(REFERENCE_ITERATIONS)
    REFERENCES.mkdir(exist_ok=True)
    np.save(path, positions)
    np.save(path.with_suffix(".energy.npy"), energy)
    return positions, energy


def budget(runner):
    """Seconds of 30 warm L-BFGS iterations (memory 5): the target's unit."""
    runner.lbfgs(30)
    return runner.lbfgs(30, warm=True)[-1]


def timed(runner, scheme):
    """(result of `scheme`(), seconds, budget): the budget measured just before and
    after, their mean, so a slow spell of the shared machine falls on both alike."""
    before = budget(runner)
    result = scheme()
    seconds = result[-1]
    return result, seconds, 0.5 * (before + budget(runner))


def converged_solve(case, tolerance=None):
    """The converged solve (``deform``'s default) against the budget and the reference.

    Returns a dict: case, vertices, newton_iterations, cg_iterations, seconds,
    budget_s, budget_ratio (time / budget), distance (largest vertex distance from
    the reference / diagonal), energy_ratio (energy / the reference's), converged.
    """
    runner = Runner(case)
    expected, expected_energy = reference(runner)
    tolerance = runner.deformer.options.tolerance if tolerance is None else tolerance
    (positions, result, _), seconds, unit = timed(runner, lambda: runner.newton(tolerance))
    distance = float(np.linalg.norm(positions - expected, axis=1).max()) / runner.deformer.diagonal
    return {
        "case": case.name,
        "vertices": len(case.vertices),
        "tolerance": tolerance,
        "newton_iterations": result.iterations,
        "cg_iterations": result.cg_iterations,
        "seconds": seconds,
        "budget_s": unit,
        "budget_ratio": seconds / unit,
        "distance": distance,
        "energy_ratio": result.energy / expected_energy,
        "converged": result.converged,
    }


def measure(case, tolerances, memories, counts):
    runner = Runner(case)
    expected, expected_energy = reference(runner)
    diagonal = runner.deformer.diagonal

    def distance(positions):
        return float(np.linalg.norm(positions - expected, axis=1).max()) / diagonal

    print(f"{case.name}: {len(case.vertices)} vertices")
    rows = []
    for memory in memories:
        for count in counts:
            (positions, energy, taken, _), seconds, unit = timed(
                runner, lambda memory=memory, count=count: runner.lbfgs(count, memory)
            )
            name = f"lbfgs m={memory}"
            rows.append((name, taken, taken, seconds, unit, distance(positions), energy))
    for tolerance in tolerances:
        (positions, result, _), seconds, unit = timed(
            runner, lambda tolerance=tolerance: runner.newton(tolerance)
        )
        solves = result.iterations + result.cg_iterations
        name = f"newton {tolerance:g}"
        row = (name, result.iterations, solves, seconds, unit, distance(positions), result.energy)
        rows.append(row)
        print(f"  {name}: {result.cg_iterations} CG iterations, converged {result.converged}")
    print(f"  {'scheme':<15} {'iters':>6} {'solves':>6} {'time':>7} {'budget':>7} {'x budget':>8} "
          f"{'distance':>9} {'energy':>9}")  # fmt: skip
    for name, iterations, solves, seconds, unit, dist, energy in rows:
        print(
            f"  {name:<15} {iterations:>6} {solves:>6} {seconds:>6.2f}s {unit:>6.2f}s "
            f"{seconds / unit:>8.2f} {100 * dist:>8.3f}% {energy / expected_energy:>9.6f}"
        )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=["tube-50k", "tube-100k", "armadillo"])
    parser.add_argument("--tolerances", type=float, nargs="+", default=[1e-4, 1e-5])
    parser.add_argument("--memories", type=int, nargs="+", default=[5, 20, 80])
    parser.add_argument("--counts", type=int, nargs="+", default=[30, 100])
    args = parser.parse_args(argv)
    for case in cases(args.cases):
        measure(case, args.tolerances, args.memories, args.counts)


if __name__ == "__main__":
    main()
