"""Ratios, targets, growth exponents and the printed tables, all from the raw samples.

Every number printed is derived here from the per-phase samples of one run and
their medians, so the JSON's ratios can be checked against its own raw numbers.
"""

import statistics

import numpy as np

# The peer phase each project phase is compared with, per column of the table.
BIND_PHASES = (
    "project.bind_naive",
    "project.bind_lse",
    "project.bind_arap",
    "project.bind_subspace",
)
UPDATE_PHASES = (
    "project.update_naive",
    "project.update_lse",
    "project.update_arap",
    "project.update_subspace",
    "project.deform_naive",
    "project.deform_lse",
    "project.targets_naive",
    "project.targets_lse",
    "project.arap_iteration",
    "project.arap_first_iteration",
)
FLOOR_OF = {
    "project.update_naive": "project.floor_naive",
    "project.update_lse": "project.floor_naive",
    "project.update_arap": "project.floor_laplacian",
    "project.update_subspace": "project.floor_laplacian",
    "project.deform_naive": "project.floor_naive",
    "project.deform_lse": "project.floor_naive",
    "project.targets_naive": "project.floor_naive",
    "project.targets_lse": "project.floor_naive",
    "project.arap_iteration": "project.floor_laplacian",
    "project.arap_first_iteration": "project.floor_laplacian",
}
COUNTERPARTS = {
    **{phase: ("blender.bind", "libigl.precompute") for phase in BIND_PHASES},
    **{phase: ("blender.update", "libigl.iteration", FLOOR_OF[phase]) for phase in UPDATE_PHASES},
}
EXPENSIVE_PHASES = (*BIND_PHASES, "blender.bind", "libigl.precompute")
DRAG_PHASES = ("project.drag_synchronous", "project.drag_coalesced")
# The engine's part of an update, and drags of the updates measured already:
# their memory is that of the update.
NO_MEMORY_PHASES = (
    "project.deform_naive",
    "project.deform_lse",
    "project.targets_naive",
    "project.targets_lse",
    *DRAG_PHASES,
)

LABELS = {
    "project.bind_naive": "project bind, naive",
    "project.bind_lse": "project bind, lse",
    "project.bind_arap": "project bind, arap",
    "project.bind_subspace": "project bind, arap with the reduced drag model",
    "project.update_naive": "project update, naive",
    "project.update_lse": "project update, lse",
    "project.update_arap": "project update, arap (a window's drag)",
    "project.update_subspace": "project update, arap, reduced drag model (a window's drag)",
    "project.drag_synchronous": "project drag, naive, synchronous",
    "project.drag_coalesced": "project drag, naive, coalesced",
    "project.deform_naive": "… of which engine deform_affine, naive",
    "project.deform_lse": "… of which engine deform_affine, lse",
    "project.targets_naive": "engine deform(targets), naive",
    "project.targets_lse": "engine deform(targets), lse",
    "project.arap_iteration": "project ARAP iteration (warm)",
    "project.arap_first_iteration": "project ARAP first guess + 1 iteration",
    "project.distortion_stretch": "distortion with each solve, stretch",
    "project.distortion_arap": "distortion with each solve, arap",
    "project.floor_naive": "floor: solve 3 RHS, L̄ᵀL̄",
    "project.floor_laplacian": "floor: solve 3 RHS, L",
    "blender.bind": "Blender modifier bind",
    "blender.update": "Blender modifier re-evaluation",
    "libigl.precompute": "libigl ARAP precomputation",
    "libigl.iteration": "libigl ARAP iteration",
}

# (name, ratio key, limit): the issues' targets, checked at 50k vertices and above (the
# binds': issue 14's, which replaced issue 5's 0.1 for both lse and arap).
TARGETS = (
    ("naive update ≤ 0.05 × modifier re-evaluation", "project.update_naive / blender.update", 0.05),
    ("naive update ≤ 1.2 × raw backend solve", "project.update_naive / project.floor_naive", 1.2),
    ("lse update ≤ 0.25 × modifier re-evaluation", "project.update_lse / blender.update", 0.25),
    ("naive bind ≤ 0.1 × modifier bind", "project.bind_naive / blender.bind", 0.1),
    ("lse bind ≤ 0.5 × modifier bind", "project.bind_lse / blender.bind", 0.5),
    ("arap bind ≤ 0.05 × modifier bind", "project.bind_arap / blender.bind", 0.05),
    ("ARAP iteration ≤ 0.5 × libigl", "project.arap_iteration / libigl.iteration", 0.5),
    ("ARAP drag update ≤ 2 × naive update", "project.update_arap / project.update_naive", 2.0),
    (
        "ARAP drag update, reduced model ≤ 2 × naive update",
        "project.update_subspace / project.update_naive",
        2.0,
    ),
    (
        "ARAP bind with the reduced model ≤ 1.5 × arap bind",
        "project.bind_subspace / project.bind_arap",
        1.5,
    ),
    ("ARAP precomputation ≤ 1 × libigl", "project.bind_arap / libigl.precompute", 1.0),
)
# The large tier's targets, in seconds (issue 12).
LARGE_TARGETS = (
    ("large tier: arap bind ≤ 60 s", "project.bind_arap", 60.0),
    ("large tier: arap bind with the reduced model ≤ 60 s", "project.bind_subspace", 60.0),
    ("large tier: arap drag update ≤ 50 ms", "project.update_arap", 0.05),
    ("large tier: arap drag update, reduced model ≤ 50 ms", "project.update_subspace", 0.05),
)
# Ratios that are targets but no column of the table: ARAP's drags against the naive
# update, the bind with the reduced model against arap's.
EXTRA_PAIRS = [
    ("project.update_arap", "project.update_naive"),
    ("project.update_subspace", "project.update_naive"),
    ("project.bind_subspace", "project.bind_arap"),
]
TARGET_MIN_VERTICES = 50_000
# ARAP's interactive shape after a drag: its energy over the converged one's (issue 12).
INTERACTIVE_ENERGY_LIMIT = 1.5
# The refinement (issue 12): the shown mesh at the converged shape within this
# many seconds of the handles' stop, and no slice longer than a frame at 30 fps
# (the Blender layer's SLICE_SECONDS, whose module imports bpy, which this one must not).
REFINEMENT_LIMIT_S = 3.0
SLICE_LIMIT_MS = 1000.0 / 30.0
# Peak memory of the scan's binds: (phase, target, limit in MiB); the reduced
# model's is issue 12's "igea's bind within 1 GB peak".
MEMORY_TARGETS = (
    ("project.bind_lse", "peak memory, lse bind of the scan ≤ 2 GB (MiB)", 2048.0),
    ("project.bind_arap", "peak memory, arap bind of the scan ≤ 2 GB (MiB)", 2048.0),
    (
        "project.bind_subspace",
        "peak memory, arap bind with the reduced model of the scan ≤ 1 GB (MiB)",
        1024.0,
    ),
)
CONVERGENCE_LIMIT = 25


def ratio_key(numerator, denominator):
    return f"{numerator} / {denominator}"


def ratios(phases):
    """Every table ratio of one case: the median over rounds of phase sample / peer sample.

    Sample i of every phase was taken in round i (``run.measure_case``), a few
    phases after or before its peer's, so each round's quotient compares the two
    under the same conditions of this shared machine; the median of the
    quotients is unmoved by a slow spell that shifts one median of a quotient of
    medians. With one sample each (binds) it is the quotient of the two.
    """
    pairs = [(phase, peer) for phase, peers in COUNTERPARTS.items() for peer in peers]
    pairs += EXTRA_PAIRS
    # ``--compare-backend``: each project phase against the same phase on that backend.
    pairs += [
        ("project." + key.partition(".")[2], key) for key in phases if key.startswith("project@")
    ]
    result = {}
    for phase, peer in pairs:
        if phase in phases and peer in phases:
            rounds = zip(phases[phase]["samples_s"], phases[peer]["samples_s"], strict=False)
            result[ratio_key(phase, peer)] = statistics.median(a / b for a, b in rounds)
    return result


def growth(cases):
    """Per phase, the exponent k of time ∝ n^k fitted (least squares in log–log) over the tubes."""
    tubes = [case for case in cases if case["kind"] == "tube"]
    if len(tubes) < 2:
        return {}
    vertices = np.array([case["vertices"] for case in tubes], dtype=np.float64)
    result = {}
    for phase in tubes[0]["phases"]:
        medians = np.array([case["phases"][phase]["median_s"] for case in tubes])
        slope = np.polyfit(np.log(vertices), np.log(medians), 1)[0]
        result[phase] = {
            "exponent": float(slope),
            "vertices": vertices.astype(int).tolist(),
            "median_s": medians.tolist(),
        }
    return result


def targets(
    cases, convergence, converged_solve=(), large_tier=None, *, interactive_shape=(), refinement=()
):
    """Each target with its value per qualifying case and whether it is met.

    `large_tier` is the large tier's case (``--large``) or None; its targets are in seconds.
    `interactive_shape` and `refinement` hold bench/interactive_shape.py's and
    bench/refinement.py's rows.
    """
    result = []
    large = [case for case in cases if case["vertices"] >= TARGET_MIN_VERTICES]
    for name, key, limit in TARGETS:
        values = {case["name"]: case["ratios"][key] for case in large if key in case["ratios"]}
        missing = f"no case with ≥ {TARGET_MIN_VERTICES} vertices"
        result.append(_target(name, limit, values, missing))
    for phase, label, limit in MEMORY_TARGETS:
        values = {
            case["name"]: case["phases"][phase]["peak_mb"]
            for case in cases
            if case["kind"] == "scan" and "peak_mb" in case["phases"].get(phase, {})
        }
        result.append(_target(label, limit, values, "no scan measured with memory"))
    values = {}
    for name, run in convergence.items():
        if isinstance(run, dict) and "iterations_to_reference" in run:
            needed = run["iterations_to_reference"]
            values[name] = needed  # None: not reached within the counts measured
    result.append(
        _target(
            "ARAP iterations to libigl's 100-iteration accuracy ≤ 25",
            CONVERGENCE_LIMIT,
            values,
            "no convergence model measured",
        )
    )
    # The converged solve's time in units of 30 warm iterations, where it lands
    # within 0.1% of the reference (None, never met, where it does not).
    values = {
        row["case"]: row["budget_ratio"] if row["distance"] <= 1e-3 else None
        for row in converged_solve
    }
    result.append(
        _target(
            "ARAP converged solve within 0.1% of the reference, × 30 warm iterations ≤ 1",
            1.0,
            values,
            "no converged solve measured",
        )
    )
    for drag_model, model_name in (("iterations", ""), ("subspace", ", reduced model")):
        result.append(
            _target(
                f"ARAP interactive shape after a drag{model_name}: energy ≤ "
                f"{INTERACTIVE_ENERGY_LIMIT:g} × converged",
                INTERACTIVE_ENERGY_LIMIT,
                {
                    row["case"]: row["energy_ratio"]
                    for row in interactive_shape
                    if row.get("drag_model", "iterations") == drag_model
                },
                "no interactive shape measured",
            )
        )
    # The refinement, where the issue asks for it (at 10⁵ vertices; every tube from
    # TARGET_MIN_VERTICES here): when the shown shape (its previews, then its result)
    # came within 0.1% of the diagonal of the result, and the longest slice.
    refined = [row for row in refinement if row["vertices"] >= TARGET_MIN_VERTICES]
    missing = f"no refinement of a tube with ≥ {TARGET_MIN_VERTICES} vertices"
    result.append(
        _target(
            f"ARAP refinement after a drag: shown within 0.1% of it ≤ {REFINEMENT_LIMIT_S:g} s",
            REFINEMENT_LIMIT_S,
            {row["case"]: row["shown_close_s"] for row in refined},
            missing,
        )
    )
    result.append(
        _target(
            f"ARAP refinement: longest slice ≤ {SLICE_LIMIT_MS:.1f} ms",
            SLICE_LIMIT_MS,
            {row["case"]: 1000 * row["longest_slice_s"] for row in refined},
            missing,
        )
    )
    for name, phase, limit in LARGE_TARGETS:
        values = {}
        if large_tier is not None and phase in large_tier["phases"]:
            values = {large_tier["name"]: large_tier["phases"][phase]["median_s"]}
        result.append(_target(name, limit, values, "no large tier (--large)"))
    return result


def _target(name, limit, values, missing):
    if not values:
        return {"target": name, "limit": limit, "values": {}, "met": None, "note": missing}
    return {
        "target": name,
        "limit": limit,
        "values": values,
        "met": all(value is not None and value <= limit for value in values.values()),
    }


# Printing -------------------------------------------------------------------


def _seconds(value):
    if value >= 1.0:
        return f"{value:.2f} s"
    return f"{value * 1000:.1f} ms" if value >= 1e-3 else f"{value * 1e6:.0f} µs"


def _ratio(value):
    if value is None:
        return "—"
    return f"{value:.3g}"


def _megabytes(value):
    return "—" if value is None else f"{value:.0f}"


def markdown_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def target_table(result):
    """Each target: its limit, the value per qualifying case (✓/✗) and whether it is met."""
    rows = []
    for target in result["targets"]:
        cells = []
        for case, value in target["values"].items():
            if value is None:
                cells.append(f"{case}: not reached ✗")
            else:
                mark = "✓" if value <= target["limit"] else "✗"
                cells.append(f"{case}: {_ratio(value)} {mark}")
        met = {True: "met", False: "not met", None: target.get("note", "")}[target["met"]]
        rows.append([target["target"], ", ".join(cells) or "—", met])
    return markdown_table(["target", "measured", "status"], rows)


def ratio_table(result):
    """Headline ratios × cases, from the same medians."""
    cases = result["cases"]
    keys = [key for _, key, _ in TARGETS]
    rows = [[key, *(_ratio(case["ratios"].get(key)) for case in cases)] for key in keys]
    return markdown_table(["ratio", *(case["name"] for case in cases)], rows)


def medians_table(result):
    """Phases × cases: median time and peak memory."""
    cases = result["cases"]
    rows = []
    for phase in cases[0]["phases"] if cases else ():
        cells = []
        for case in cases:
            entry = case["phases"][phase]
            peak = entry.get("peak_mb")
            memory = "" if peak is None else f" · {peak:.0f} MiB"
            cells.append(_seconds(entry["median_s"]) + memory)
        rows.append([LABELS.get(phase, phase), *cells])
    return markdown_table(["median · peak memory", *(case["name"] for case in cases)], rows)


def case_table(case):
    """Every phase of one case: median, its ratios to each peer, memory."""
    rows = []
    for phase, entry in case["phases"].items():
        peers = COUNTERPARTS.get(phase, ())
        cells = {"blender": None, "libigl": None, "floor": None}
        for peer in peers:
            column = "floor" if peer.startswith("project.") else peer.split(".")[0]
            cells[column] = case["ratios"].get(ratio_key(phase, peer))
        rows.append(
            [
                LABELS.get(phase, phase),
                _seconds(entry["median_s"]),
                _ratio(cells["blender"]),
                _ratio(cells["libigl"]),
                _ratio(cells["floor"]),
                _megabytes(entry.get("peak_mb")),
                _megabytes(entry.get("increment_mb")),
            ]
        )
    header = ["phase", "median", "÷ modifier", "÷ libigl", "÷ floor", "peak MiB", "+MiB"]
    return markdown_table(header, rows)


def backend_table(result):
    """``--compare-backend``: each project phase ÷ the same phase on that backend, per case."""
    backend = result["meta"].get("compare_backend")
    if not backend:
        return ""
    other = f"project@{backend}"
    keys = [key for key in result["cases"][0]["phases"] if key.startswith(other + ".")]
    rows = []
    for key in keys:
        phase = "project." + key.partition(".")[2]
        cells = [_ratio(case["ratios"].get(ratio_key(phase, key))) for case in result["cases"]]
        memory = []
        for case in result["cases"]:
            ours, theirs = case["phases"].get(phase, {}), case["phases"][key]
            if "peak_mb" in ours and "peak_mb" in theirs:
                memory.append(f"{ours['peak_mb']:.0f}/{theirs['peak_mb']:.0f}")
        rows.append([LABELS.get(phase, phase), *cells, ", ".join(memory)])
    header = ["phase", *(case["name"] for case in result["cases"]), f"peak MiB auto/{backend}"]
    return markdown_table(header, rows)


def coalescing_table(result):
    """Per case: each drag's solve count and median, and coalesced ÷ synchronous ("" if none)."""
    rows = []
    for case in result["cases"]:
        facts, phases = case["facts"]["project"], case["phases"]
        if not all(phase in phases for phase in DRAG_PHASES):
            continue
        cells = [case["name"]]
        for phase in DRAG_PHASES:
            drag = facts[phase.removeprefix("project.")]
            cells.append(
                f"{drag['solves']} / {drag['moves']} · {_seconds(phases[phase]['median_s'])}"
            )
        synchronous, coalesced = (phases[phase]["median_s"] for phase in DRAG_PHASES)
        rows.append([*cells, _ratio(coalesced / synchronous)])
    header = [
        "case",
        "synchronous: solves / moves · median",
        "coalesced: solves / moves · median",
        "coalesced ÷ synchronous",
    ]
    return markdown_table(header, rows) if rows else ""


def growth_table(result):
    rows = [
        [LABELS.get(phase, phase), f"{entry['exponent']:.2f}"]
        for phase, entry in result["growth"].items()
    ]
    return markdown_table(["phase", "time ∝ n^k, k ="], rows)


def convergence_table(result):
    rows = []
    for name, run in result["convergence"].items():
        if not isinstance(run, dict) or "libigl" not in run:
            continue
        counts = run["project_iterations"]
        at = {k: v for k, v in zip(counts, run["project"], strict=True)}
        needed = run["iterations_to_reference"]
        shown = f"> {counts[-1]}" if needed is None else str(needed)
        rows.append(
            [
                name,
                f"{run['libigl'][0]:.3g}",
                f"{run['libigl'][9]:.3g}",
                f"{run['libigl_reference']:.3g}",
                f"{at[1]:.3g}",
                f"{at[10]:.3g}" if 10 in at else "—",
                f"{at[counts[-1]]:.3g} ({counts[-1]})",
                shown,
            ]
        )
    header = [
        "problem", "libigl 1 it.", "libigl 10", "libigl 100",
        "project 1", "project 10", "project last (k)", "project k to reach libigl 100",
    ]  # fmt: skip
    return markdown_table(header, rows)


def converged_solve_table(result):
    rows = [
        [
            row["case"],
            f"{row['vertices']:,}",
            str(row["newton_iterations"]),
            str(row["cg_iterations"]),
            _seconds(row["seconds"]),
            _seconds(row["budget_s"]),
            _ratio(row["budget_ratio"]),
            f"{100 * row['distance']:.4f}%",
            f"{row['energy_ratio']:.6f}",
        ]
        for row in result.get("converged_solve", [])
    ]
    header = [
        "case", "vertices", "Newton it.", "CG it.", "time", "30 warm it.", "× 30 warm it.",
        "distance / diagonal", "energy / reference",
    ]  # fmt: skip
    return markdown_table(header, rows)


def interactive_shape_table(result):
    rows = [
        [
            row["case"],
            row.get("drag_model", "iterations"),
            f"{row['vertices']:,}",
            str(row["steps"]),
            _seconds(row["step_median_s"]),
            f"{100 * row['distance']:.2f}%",
            f"{row['energy_ratio']:.3f}",
        ]
        for row in result.get("interactive_shape", [])
    ]
    header = [
        "case",
        "drag model",
        "vertices",
        "drag steps",
        "step (median)",
        "distance / diagonal",
        "E / E*",
    ]
    return markdown_table(header, rows)


def refinement_table(result):
    rows = [
        [
            row["case"],
            f"{row['vertices']:,}",
            _seconds(row["drag_median_s"]),
            _seconds(row["refine_s"]),
            _seconds(row["shown_close_s"]),
            f"{row['slices']} ({row['overrun_slices']} over)",
            _seconds(row["longest_slice_s"]),
            f"{row['iterations']} / {row['cg_iterations']}",
            _seconds(row["cold_converged_s"]),
        ]
        for row in result.get("refinement", [])
    ]
    header = [
        "case", "vertices", "drag step (median)", "refinement", "shown within 0.1% after",
        "slices (over 1/30 s)", "longest slice", "Newton / CG it.", "cold converged solve",
    ]  # fmt: skip
    return markdown_table(header, rows)


def _sampling(meta):
    counts = f"medians of {meta['repeats']} samples per phase, {meta['bind_repeats']} for binds"
    if "fast_repeats" in meta:  # absent from runs before fast phases were resampled
        counts += (
            f", up to {meta['fast_repeats']} for phases under {meta['fast_sample_s']:g} s;"
            " ratios are medians of same-round quotients"
        )
    return f"{counts}; memory: {meta['memory_method']}"


def render(result):
    """The whole report as text (markdown tables)."""
    meta = result["meta"]
    parts = [
        f"Laplace benchmark — {meta['date']}, {meta['machine']}",
        _sampling(meta),
        f"project update path: {meta['update_path']}",
        "",
        "Targets (ratios at ≥ 50k vertices, same run):",
        target_table(result),
        "",
        "Ratios:",
        ratio_table(result),
        "",
        "Medians:",
        medians_table(result),
    ]
    for case in result["cases"]:
        blender = case["facts"].get("blender", {})
        if "solved" not in blender:  # a focused run without the modifier's phases
            outcome = "Blender modifier not measured"
        elif blender["solved"]:
            miss = _ratio(blender.get("constraint_miss"))
            outcome = f"Blender modifier misses its constraints by {miss} × scale"
        else:
            outcome = "Blender modifier FOUND NO SOLUTION (its ratios compare with a no-op)"
        lse = case["facts"].get("project", {}).get("bind_lse", {})
        if lse.get("lse_solver"):
            solver = lse["lse_solver"]
            if solver == "iterative":
                solver += f" ({lse['cg_iterations']} CG iterations at bind)"
            outcome += f"; lse solver: {solver}"
        drag = case["facts"].get("project", {}).get("update_arap", {})
        if "from_converged" in drag:
            outcome += f"; arap drag update {_ratio(drag['from_converged'])} × scale from converged"
        parts += [
            "",
            f"{case['name']}: {case['vertices']:,} vertices, {case['triangles']:,} triangles, "
            f"{case['fixed']:,} fixed, {case['handle']:,} handle; {outcome}",
            case_table(case),
        ]
    backends = backend_table(result)
    if backends:
        backend = result["meta"]["compare_backend"]
        parts += ["", f"auto ÷ {backend} (the same phases, every factorization on {backend}):"]
        parts += [backends]
    coalescing = coalescing_table(result)
    if coalescing:
        parts += [
            "",
            "Coalescing (Empty moves in a row, an update after each; coalesced: the interactive"
            " path forced, then the timer run once):",
            coalescing,
        ]
    if result["growth"]:
        parts += ["", "Growth with the vertex count (tubes):", growth_table(result)]
    if result["convergence"].get("skipped"):
        parts += ["", f"Convergence: skipped ({result['convergence']['skipped']})"]
    else:
        parts += ["", "ARAP convergence:", convergence_table(result)]
    if result.get("converged_solve"):
        parts += [
            "",
            "ARAP converged solve (target: ≤ 0.1% of the diagonal from a 1000-iteration "
            "reference in ≤ the time of 30 warm iterations):",
            converged_solve_table(result),
        ]
    if result.get("interactive_shape"):
        parts += [
            "",
            "ARAP interactive shape after a drag, against the converged shape at its last pose"
            f" (target: E / E* ≤ {INTERACTIVE_ENERGY_LIMIT:g}):",
            interactive_shape_table(result),
        ]
    if result.get("refinement"):
        steps = sorted({row["steps"] for row in result["refinement"]})
        parts += [
            "",
            f"ARAP refinement after a drag of {'/'.join(map(str, steps))} interactive steps, in"
            f" 1/30 s slices (target: the shown shape within 0.1% of the result ≤"
            f" {REFINEMENT_LIMIT_S:g} s, no slice over 1/30 s):",
            refinement_table(result),
        ]
    large = result.get("large")
    if large:
        drag = large["facts"].get("project", {}).get("update_arap", {})
        parts += [
            "",
            f"Large tier: {large['name']}, {large['vertices']:,} vertices; arap drag update "
            f"{_ratio(drag.get('from_converged'))} × scale from the converged shape",
            case_table(large),
        ]
    return "\n".join(parts)
