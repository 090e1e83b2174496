"""One benchmark run: every system on every case, then memory, convergence and the report."""

import dataclasses
import datetime
import fnmatch
import os
import platform
import statistics
import subprocess
import sys

import numpy as np

from . import arap_convergence, convergence, interactive_shape, meshes, report
from .timing import memory_in_fresh_process, sample, samples
from .worker import system_class

# Blender first: its constructor resets the scene that the others then share.
SYSTEMS = ("blender", "project", "libigl")
FULL_SIZES = (10_000, 50_000, 100_000)
QUICK_SIZES = (2_000, 5_000)
# The large tier (``--large``): a tube of this many vertices, measured on the
# phases its targets name only (a modifier bind there takes minutes), without
# memory (each fresh process would bind it again).
LARGE_SIZE = 1_000_000
LARGE_PHASES = (
    "project.bind_arap",
    "project.bind_subspace",
    "project.update_naive",
    "project.update_arap",
    "project.update_subspace",
)
WARM_UP_SIZE = 300
# A phase whose samples all stay under this keeps being sampled up to
# ``Options.fast_repeats`` times: its median and its paired ratios then rest on
# more rounds for a few seconds more.
FAST_SAMPLE_SECONDS = 2.0


@dataclasses.dataclass
class Options:
    sizes: tuple = FULL_SIZES
    scan: bool = True
    repeats: int = 5
    bind_repeats: int = 3
    fast_repeats: int = 15
    memory: bool = True
    convergence: bool = True
    quick: bool = False
    # fnmatch patterns of "system.phase" keys to measure (None: all), e.g.
    # "project.bind_*" "blender.bind": a focused run of a few phases.
    phases: tuple | None = None
    # A concrete backend measured beside "auto" as system "project@<backend>".
    compare_backend: str | None = None
    large: bool = False
    large_size: int = LARGE_SIZE
    # Set on the large tier's own measurement: its facts skip what needs a
    # converged ARAP solve of the whole mesh (minutes at 1M vertices).
    large_tier: bool = False


def system_names(options):
    """The systems measured, Blender's first; ``project@<backend>`` after the project's."""
    names = list(SYSTEMS)
    if options.compare_backend:
        names.insert(names.index("project") + 1, f"project@{options.compare_backend}")
    return names


def generic(key):
    """ "project@cholmod.bind_naive" → "project.bind_naive": how report.py knows the phase."""
    system, _, phase = key.partition(".")
    return f"{system.partition('@')[0]}.{phase}"


def selected(key, options):
    """Whether phase `key` ("system.phase") is measured in this run."""
    return options.phases is None or any(fnmatch.fnmatchcase(key, p) for p in options.phases)


def log(message):
    print(message, file=sys.stderr, flush=True)


def cases(options):
    """The tubes, and the scan when asked for and present."""
    result = [meshes.tube(size) for size in options.sizes]
    igea = meshes.SHARED_MESHES / "igea.ply"
    if options.scan and igea.exists():
        result.append(meshes.scan(igea, "igea"))
    elif options.scan:
        log(f"igea: {igea} not found, skipped")
    return result


def converged_solves(options):
    """ARAP's converged solve on each tube and, with the scan, the held-out armadillo.

    Its time against 30 warm L-BFGS iterations measured around it, and its
    distance from a 1000-iteration reference (bench/arap_convergence.py).
    """
    cases = [meshes.tube(size) for size in options.sizes]
    if options.scan:
        cases += list(arap_convergence.cases(["armadillo"]))
    rows = []
    for case in cases:
        log(f"converged solve: {case.name}")
        rows.append(arap_convergence.converged_solve(case))
    return rows


def interactive_shapes(options):
    """ARAP's shape after a drag against the converged one (bench/interactive_shape.py).

    On each tube, igea's edit with the scan, and the Botsch–Sorkine models (the
    bar alone in a quick run), with each drag model.
    """
    chosen = cases(options)
    models = convergence.QUICK_MODELS if options.quick else interactive_shape.BOTSCH_SORKINE
    chosen += [case for case in map(interactive_shape.botsch_sorkine, models) if case is not None]
    rows = []
    for case in chosen:
        for drag_model in interactive_shape.DRAG_MODELS:
            log(f"interactive shape: {case.name}, {drag_model}")
            rows.append(interactive_shape.measure(case, drag_model=drag_model))
    return rows


def refinements(options):
    """ARAP's refinement after a drag on each tube (bench/refinement.py).

    Imported here: it reads the Blender layer's slice and preview constants,
    whose module imports ``bpy``, which nothing measured before needs.
    """
    from . import refinement

    rows = []
    for size in options.sizes:
        case = meshes.tube(size)
        log(f"refinement: {case.name}")
        rows.append(refinement.measure(case, refinement.DRAG_STEPS))
    return rows


def warm_up(options):
    """Run every measured phase once on a tiny tube, untimed: imports and first-call costs paid."""
    case = meshes.tube(WARM_UP_SIZE)
    for name in system_names(options):
        phases = [p for p in system_class(name).phases if selected(f"{name}.{p}", options)]
        if not phases:
            continue
        system = system_class(name)(case)
        for phase in phases:
            samples(system, phase, 1)
        system.close()


def measure_case(case, options):
    """Medians (and memory) of every phase of every system on `case`.

    The systems coexist and their samples are interleaved: every round takes one
    sample of each phase of each system in turn, so a slow spell of this shared
    machine falls on the phases a ratio compares alike instead of on whichever
    system happened to be measured then, and sample i of every phase is from
    round i (``report.ratios`` pairs them). Blender's system is built first: it
    starts the empty scene the project's objects are then added to.
    """
    names = [
        name
        for name in system_names(options)
        if any(selected(f"{name}.{p}", options) for p in system_class(name).phases)
    ]
    systems = [system_class(name)(case) for name in names]
    plan = []
    for system in systems:
        for phase in system.phases:
            key = f"{system.name}.{phase}"
            if not selected(key, options):
                continue
            expensive = generic(key) in report.EXPENSIVE_PHASES
            repeats = options.bind_repeats if expensive else options.repeats
            most = repeats if expensive else max(repeats, options.fast_repeats)
            system.setup(phase)
            plan.append((system, phase, key, repeats, most))
    seconds = {key: [] for _, _, key, _, _ in plan}
    for round_index in range(max(most for *_, most in plan)):
        for system, phase, key, repeats, most in plan:
            taken = seconds[key]
            # Once a phase stops being sampled it never resumes: sample i is round i's.
            fast = len(taken) == round_index and max(taken, default=0.0) < FAST_SAMPLE_SECONDS
            if round_index < repeats or (round_index < most and fast):
                taken.append(sample(system, phase))
    phases = {}
    for _, _, key, _, _ in plan:
        phases[key] = {"median_s": statistics.median(seconds[key]), "samples_s": seconds[key]}
        log(f"  {key}: {phases[key]['median_s']:.4f} s ({len(seconds[key])} samples)")
    facts = {system.name: system.facts(converged=not options.large_tier) for system in systems}
    for system in systems:
        system.close()
    if options.memory:
        for key in [key for key in phases if generic(key) not in report.NO_MEMORY_PHASES]:
            name, phase = key.split(".")
            phases[key].update(memory_in_fresh_process(case.spec, name, phase))
            log(f"  {key}: peak {phases[key]['peak_mb']:.0f} MiB")
    return {
        "name": case.name,
        "kind": case.spec["kind"],
        "vertices": len(case.vertices),
        "triangles": len(case.triangles),
        "fixed": len(case.fixed),
        "handle": len(case.handle),
        "scale": case.scale,
        "phases": phases,
        "facts": facts,
        "ratios": report.ratios(phases),
    }


def _git(*arguments):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run(
        ["git", *arguments], cwd=root, capture_output=True, text=True, check=False
    )
    return done.stdout.strip() if done.returncode == 0 else None


def _versions():
    import cholespy  # noqa: F401  (present: the backend needs it)
    import igl
    import scipy

    from laplace_addon.core import resolve_backend

    versions = {"python": platform.python_version(), "numpy": np.__version__}
    versions["scipy"] = scipy.__version__
    versions["libigl"] = getattr(igl, "__version__", None) or _distribution_version("libigl")
    versions["cholespy"] = _distribution_version("cholespy")
    versions["cvxopt"] = _distribution_version("cvxopt")
    versions["bpy"] = _distribution_version("bpy")
    versions["backend"] = resolve_backend("auto")
    return versions


def _distribution_version(name):
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def meta(options):
    changed = _git("status", "--porcelain", "--", "laplace_addon")
    return {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
        "commit": _git("rev-parse", "--short", "HEAD"),
        # The engine may be measured with uncommitted changes; say so.
        "uncommitted_engine_changes": bool(changed),
        "versions": _versions(),
        "environment": {k: v for k, v in os.environ.items() if k.startswith("OPENBLAS")},
        "repeats": options.repeats,
        "bind_repeats": options.bind_repeats,
        "fast_repeats": options.fast_repeats,
        "fast_sample_s": FAST_SAMPLE_SECONDS,
        "quick": options.quick,
        "sizes": list(options.sizes),
        "phases": list(options.phases) if options.phases else "all",
        "compare_backend": options.compare_backend,
        "large": options.large_size if options.large else None,
    }


def run(options):
    """The whole benchmark; returns the result dict (the JSON)."""
    log("warm-up")
    warm_up(options)
    result = {"meta": meta(options), "cases": []}
    for case in cases(options):
        log(f"{case.name} ({len(case.vertices)} vertices)")
        result["cases"].append(measure_case(case, options))
    if options.large:
        case = meshes.tube(options.large_size)
        log(f"{case.name} ({len(case.vertices)} vertices), the large tier")
        tier = dataclasses.replace(options, phases=LARGE_PHASES, memory=False, large_tier=True)
        result["large"] = measure_case(case, tier)
    paths = {
        case["facts"]["project"]["update_naive"]["mode"]
        for case in result["cases"]
        if "update_naive" in case["facts"].get("project", {})
    }
    result["meta"]["update_path"] = ", ".join(sorted(paths))
    methods = {
        entry["memory_method"]
        for case in result["cases"]
        for entry in case["phases"].values()
        if "memory_method" in entry
    }
    result["meta"]["memory_method"] = ", ".join(sorted(methods)) or "not measured"
    if options.convergence:
        log("convergence")
        result["convergence"] = convergence.run(quick=options.quick)
        result["converged_solve"] = converged_solves(options)
        result["interactive_shape"] = interactive_shapes(options)
        result["refinement"] = refinements(options)
    else:
        result["convergence"] = {"skipped": "--no-convergence"}
        result["converged_solve"] = []
        result["interactive_shape"] = []
        result["refinement"] = []
    result["growth"] = report.growth(result["cases"])
    result["targets"] = report.targets(
        result["cases"],
        result["convergence"],
        result["converged_solve"],
        result.get("large"),
        interactive_shape=result["interactive_shape"],
        refinement=result["refinement"],
    )
    return result
