"""``python -m laplace_addon deform``: read, bind once, deform, write — or change nothing.

Every input is read, bound and deformed before anything is written, and each
output goes to a temporary file in its directory that is renamed into place
only when all of them succeeded: a bad input anywhere leaves no output file.
Progress goes to stderr, the summary (or ``--json``) to stdout, and a failure is
one line on stderr with the exit code of :mod:`.options`.
"""

import dataclasses
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from ..core import LaplacianDeformer, distortion
from ..core.validation import in_single_precision
from ..io import selection_files, transforms
from ..io.obj_text import ObjError
from . import options
from .mesh_files import MeshFileError, MeshSource
from .progress import Progress

PROGRAM = "laplace"


def main(argv=None):
    """Run the command line `argv` (default ``sys.argv[1:]``); return the exit code.

    Warnings never reach stderr, which holds at most the one error line: what
    they would warn of (an overflow, say) shows in the final finiteness check.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _main(sys.argv[1:] if argv is None else argv)


def _main(argv):
    try:
        plan = options.parse(argv)
    except options.UsageError as error:
        return _fail(f"{error} (see --help)", options.EXIT_USAGE)
    except ValueError as error:
        return _fail(error, options.EXIT_BAD_INPUT)
    progress = Progress(plan.progress)
    jobs = []
    for index, path in enumerate(plan.inputs):
        try:
            jobs.append(_deform(plan, index, progress))
        except (MeshFileError, ObjError, ValueError, RuntimeError) as error:
            # RuntimeError: a factorization that fails (say, a numerically singular
            # system) is still about this input, not a bug to show as a traceback.
            progress.clear()
            message = str(error)
            if not message.startswith(str(path)):
                message = f"{path}: {message}"
            return _fail(message, options.EXIT_BAD_INPUT)
        except MemoryError:
            progress.clear()
            return _fail(
                f"{path}: out of memory ({plan.options.method}); nothing written",
                options.EXIT_BAD_INPUT,
            )
        except KeyboardInterrupt:
            progress.clear()
            return _fail("interrupted; nothing written", 130)
    try:
        _write_all(jobs, progress)
    except OSError as error:
        progress.clear()
        return _fail(f"cannot write output: {error}; nothing written", options.EXIT_WRITE_FAILED)
    except KeyboardInterrupt:
        progress.clear()
        return _fail("interrupted; nothing written", 130)
    progress.clear()
    try:
        for job in jobs:
            print(
                json.dumps(_json_safe(job.report), allow_nan=False)
                if plan.json
                else _summary(job.report),
                flush=True,
            )
    except BrokenPipeError:
        # The reader (``| head -1``) stopped listening; every output is written.
        # Point stdout at /dev/null so that the interpreter's final flush cannot fail.
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    return options.EXIT_OK


def _json_safe(report):
    """`report` with every non-finite float as None (JSON has no NaN or infinity)."""
    return {
        key: None if isinstance(value, float) and not math.isfinite(value) else value
        for key, value in report.items()
    }


def _fail(message, code):
    print(f"{PROGRAM}: error: {message}", file=sys.stderr, flush=True)
    return code


@dataclasses.dataclass
class _Job:
    """One input, deformed and waiting to be written."""

    source: MeshSource
    output: Path
    positions: np.ndarray
    report: dict
    y_up: bool


def _deform(plan, index, progress):
    """Read input `index`, bind it once and deform it; nothing is written yet."""
    path, output = plan.inputs[index], plan.outputs[index]
    if len(plan.inputs) > 1:
        progress.prefix = f"{index + 1}/{len(plan.inputs)} {path.name} "
    progress.update(0.0, "reading")
    start = time.perf_counter()
    source = MeshSource(path, plan.object_name)
    read_seconds = time.perf_counter() - start
    count = len(source.vertices)
    roles = _roles(plan, source)
    handle_vertices = np.concatenate(roles["handles"])
    with progress.during(0.1, f"binding {count:,} vertices ({plan.options.method})"):
        deformer = LaplacianDeformer(
            source.vertices,
            source.triangles,
            roles["anchors"],
            handle_vertices,
            roi=roles["roi"],
            **plan.options.as_dict(),
        )
    targets = np.concatenate(
        [
            transforms.apply_affine(handle.motion(source.vertices[group]), source.vertices[group])
            for handle, group in zip(plan.handles, roles["handles"], strict=True)
        ]
    )
    if not np.isfinite(targets).all():
        raise ValueError(f"{path}: the handle motion gives non-finite positions")
    positions, solve = _solve(deformer, targets, progress)
    if not np.isfinite(positions).all():
        raise ValueError(
            "the deformation gave non-finite positions (the mesh's scale or the motion "
            "is beyond what double precision holds); nothing written"
        )
    if source.stores_single(output) and in_single_precision(positions) is None:
        raise ValueError(
            f"the deformation gave positions beyond single precision (3.4e38), which a "
            f"{Path(output).suffix} output stores; nothing written"
        )
    stats = deformer.stats
    report = {
        "input": str(path),
        "output": str(output),
        "object": source.object_name,
        "vertices": count,
        "triangles": stats.triangles,
        "method": stats.method,
        "weights": stats.weights,
        "constraints": stats.constraints,
        "backend": stats.backend,
        "lse_solver": stats.lse_solver or None,
        "handles": len(plan.handles),
        "handle_vertices": len(handle_vertices),
        "anchor_vertices": len(roles["anchors"]),
        "anchor_handle_overlap": roles["overlap"],
        "roi_vertices": count if roles["roi"] is None else len(roles["roi"]),
        "unknowns": stats.unknowns,
        "factorizations": stats.factorizations,
        "read_seconds": read_seconds,
        "bind_seconds": stats.bind_seconds,
        "factor_seconds": stats.factor_seconds,
        **solve,
        "max_residual": stats.max_residual,
        "unconstrained_vertices": stats.unconstrained_vertices,
        # Mean and largest per-vertex distortion (core.distortion), dimensionless.
        "distortion": {
            kind: distortion.summary(
                distortion.vertex_distortion(source.vertices, positions, source.triangles, kind)
            )
            for kind in distortion.KINDS
        },
    }
    return _Job(source, output, positions, report, plan.y_up)


def _roles(plan, source):
    """Anchor, region and per-handle vertex indices for `source`, from files or groups."""
    count = len(source.vertices)
    if plan.sel is not None:
        selection = selection_files.read_sel(plan.sel, count)
        return {
            "anchors": selection.anchors,
            "roi": selection.region,
            "handles": [selection.handle],
            "overlap": 0,
        }

    def members(value, role):
        if os.path.isfile(value):
            return selection_files.read_indices(value, count, f"{role} file")
        if source.format != ".blend":
            raise MeshFileError(
                f"{role} {value}: no such file (vertex-group names need a .blend input)"
            )
        return source.vertex_group(value, role)

    handles = [members(handle.source, "handle") for handle in plan.handles]
    if len(handles) > 1:
        distinct, counts = np.unique(np.concatenate(handles), return_counts=True)
        if (counts > 1).any():
            raise ValueError(f"vertex {int(distinct[counts > 1][0])} belongs to two handles")
    anchors = members(plan.anchors, "anchors") if plan.anchors else np.empty(0, np.int64)
    # Blender's own Laplacian Deform asks for anchors that include the handles: handles win.
    all_handles = np.concatenate(handles)
    overlap = int(np.isin(anchors, all_handles).sum())
    anchors = np.setdiff1d(anchors, all_handles)
    roi = members(plan.roi, "roi") if plan.roi else None
    return {"anchors": anchors, "roi": roi, "handles": handles, "overlap": overlap}


def _solve(deformer, targets, progress):
    """Deformed positions for `targets`; the bar shows the solve's elapsed time meanwhile.

    The engine runs its ARAP iterations inside one ``deform`` call and reports
    them afterwards, so the bar cannot advance per iteration.
    """
    label = (
        "solving"
        if deformer.method != "arap"
        else f"ARAP to convergence (at most {deformer.max_iterations} Newton iterations)"
    )
    with progress.during(0.4, label):
        positions = deformer.deform(targets)
    stats = deformer.stats
    progress.update(
        0.95, f"solved in {stats.iterations} iterations" if stats.iterations else "solved"
    )
    return positions, {
        "solve_seconds": stats.solve_seconds,
        "iterations": stats.iterations,
        "cg_iterations": stats.cg_iterations,
        "energy": stats.energy if deformer.method == "arap" else None,
    }


def _write_all(jobs, progress):
    """Write every job beside its output, then put them all in place, or none.

    Each output is first written to a temporary file in its own directory (so
    the rename is atomic, and with the output's suffix, which exporters
    check). Only when all are written does any replace its output; a file
    replaced is kept aside until every rename succeeded, and put back if one
    fails. Temporary names are short, whatever the output's name.
    """
    tag = f".laplace-{os.getpid()}"
    written = []
    try:
        for number, job in enumerate(jobs, start=1):
            progress.update(0.97, f"writing {job.output.name} ({number}/{len(jobs)})")
            job.output.parent.mkdir(parents=True, exist_ok=True)
            temporary = job.output.with_name(f"{tag}-{number}.partial{job.output.suffix}")
            written.append(temporary)
            start = time.perf_counter()
            job.source.write(job.positions, temporary, y_up=job.y_up)
            job.report["write_seconds"] = time.perf_counter() - start
    except BaseException:
        for temporary in written:
            temporary.unlink(missing_ok=True)
        raise
    for job in jobs:
        if job.output.is_dir():
            raise IsADirectoryError(f"{job.output} is a directory")
    placed = []  # (output, the file it replaced, moved aside, or None)
    try:
        for number, (temporary, job) in enumerate(zip(written, jobs, strict=True), start=1):
            aside = None
            if job.output.exists():
                aside = job.output.with_name(f"{tag}-{number}.replaced{job.output.suffix}")
                os.replace(job.output, aside)
            placed.append((job.output, aside))
            os.replace(temporary, job.output)
    except BaseException:
        for output, aside in reversed(placed):
            if aside is not None:
                os.replace(aside, output)
            elif output.exists():
                output.unlink()
        for temporary in written:
            temporary.unlink(missing_ok=True)
        raise
    for _, aside in placed:
        if aside is not None:
            aside.unlink(missing_ok=True)


def _summary(report):
    if report["method"] == "arap":
        iterations = f", {report['iterations']} iterations"
    elif report["lse_solver"] == "iterative":
        iterations = f", {report['cg_iterations']} CG iterations"
    else:
        iterations = ""
    return (
        f"{report['input']} -> {report['output']}: {report['vertices']:,} vertices, "
        f"{report['method']}, bind {report['bind_seconds']:.2f} s, "
        f"solve {report['solve_seconds']:.2f} s{iterations}, "
        f"max constraint residual {report['max_residual']:.2g}"
    )
