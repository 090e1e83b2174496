"""The benchmark end to end on tiny tubes: the JSON's structure, and every derived
number (medians, ratios, growth exponents, target values, convergence answers)
recomputed from the raw numbers it holds. Nothing here asserts a speed."""

import copy
import json
import pathlib
import statistics

import numpy as np
import pytest

pytest.importorskip("bpy", reason="the benchmark drives Blender through the bpy module")
pytest.importorskip("igl", reason="the benchmark compares with libigl")

from bench import report
from bench import run as bench_run
from tests.subprocesses import run_python

pytestmark = [pytest.mark.blender, pytest.mark.slow]  # one quick benchmark run: ~50 s
SIZES = (300, 600)
LARGE_SIZE = 900  # the large tier's path on a tiny tube
ROOT = pathlib.Path(__file__).resolve().parent.parent
PROJECT_PHASES = {
    "bind_naive", "bind_lse", "bind_arap", "bind_subspace", "update_naive", "update_lse",
    "update_arap", "update_subspace", "drag_synchronous",
    "drag_coalesced", "deform_naive", "deform_lse", "targets_naive", "targets_lse",
    "arap_iteration", "arap_first_iteration", "distortion_stretch", "distortion_arap",
    "floor_naive", "floor_laplacian",
}  # fmt: skip
PHASES = (
    {f"project.{p}" for p in PROJECT_PHASES}
    | {"blender.bind", "blender.update"}
    | {"libigl.precompute", "libigl.iteration"}
)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    done = run_python(
        "-m", "bench", "--quick", "--sizes", *SIZES, "--large", "--large-size", LARGE_SIZE,
        "--out", out, cwd=ROOT, timeout=900,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(out.read_text()), done.stdout, out


def test_cases_hold_every_phase_with_samples_medians_and_memory(run):
    result, _, _ = run
    meta = result["meta"]
    assert meta["quick"] and meta["sizes"] == list(SIZES)
    assert [case["kind"] for case in result["cases"]] == ["tube", "tube"]
    for case in result["cases"]:
        assert set(case["phases"]) == PHASES
        for key, entry in case["phases"].items():
            samples = entry["samples_s"]
            if key in report.EXPENSIVE_PHASES:
                assert len(samples) == meta["bind_repeats"]
            else:
                # At least `repeats`; more only while every sample stays fast, and then
                # up to `fast_repeats` unless one turns slow.
                fast = bench_run.FAST_SAMPLE_SECONDS
                assert meta["repeats"] <= len(samples) <= meta["fast_repeats"]
                if len(samples) > meta["repeats"]:
                    assert max(samples[:-1]) < fast
                if len(samples) < meta["fast_repeats"]:
                    assert max(samples) >= fast or len(samples) == meta["repeats"]
            assert entry["median_s"] == statistics.median(entry["samples_s"])
            assert all(seconds > 0 for seconds in entry["samples_s"])
            if key in report.NO_MEMORY_PHASES:
                assert "peak_mb" not in entry
                continue
            assert entry["peak_mb"] > 0
            assert entry["peak_mb"] >= entry["start_mb"] - 1e-9
            assert entry["increment_mb"] == pytest.approx(entry["peak_mb"] - entry["start_mb"])
            assert entry["memory_method"] in meta["memory_method"]


def test_ratios_are_the_medians_of_same_round_quotients(run):
    result, _, _ = run
    for case in result["cases"]:
        phases = case["phases"]
        expected = {
            f"{phase} / {peer}" for phase, peers in report.COUNTERPARTS.items() for peer in peers
        }
        expected |= {f"{phase} / {peer}" for phase, peer in report.EXTRA_PAIRS}
        assert set(case["ratios"]) == expected
        for key, value in case["ratios"].items():
            numerator, denominator = (phases[name]["samples_s"] for name in key.split(" / "))
            rounds = min(len(numerator), len(denominator))
            quotients = np.divide(numerator[:rounds], denominator[:rounds])
            assert value == pytest.approx(float(np.median(quotients)), rel=1e-12)


def test_growth_exponents_fit_the_medians(run):
    result, _, _ = run
    cases = result["cases"]
    vertices = np.log([case["vertices"] for case in cases])
    assert set(result["growth"]) == PHASES
    for phase, entry in result["growth"].items():
        medians = [case["phases"][phase]["median_s"] for case in cases]
        slope = (np.log(medians[1]) - np.log(medians[0])) / (vertices[1] - vertices[0])
        assert entry["exponent"] == pytest.approx(slope, rel=1e-9, abs=1e-12)
        assert entry["median_s"] == medians


def test_targets_use_only_cases_from_50k_vertices(run):
    result, _, _ = run
    by_name = {target["target"]: target for target in result["targets"]}
    for name, _, _ in report.TARGETS:
        # The tiny tubes qualify for no speed target: none is judged on them.
        assert by_name[name]["values"] == {} and by_name[name]["met"] is None


def test_systems_really_deformed(run):
    result, _, _ = run
    for case in result["cases"]:
        blender = case["facts"]["blender"]
        assert blender["bound"] and blender["solved"] and blender["largest_displacement"] > 0.1
        for method in ("naive", "lse"):
            live = case["facts"]["project"][f"update_{method}"]
            assert live["largest_displacement"] > 0.1
            assert live["mesh_vs_engine"] < 1e-5  # float32 mesh vs float64 engine
            assert live["constraint_miss"] < 1e-5
        project = case["facts"]["project"]
        # ARAP's drag update takes the interactive shape, as a window's drag does,
        # with the constraints exact; how far it is from converged is reported.
        for method in ("arap", "subspace"):
            drag = project[f"update_{method}"]
            assert drag["result"] == "interactive"
            assert drag["largest_displacement"] > 0.1 and drag["constraint_miss"] < 1e-5
            assert 0.0 <= drag["from_converged"] < drag["largest_displacement"]
        synchronous, coalesced = project["drag_synchronous"], project["drag_coalesced"]
        assert synchronous["solves"] == synchronous["moves"] == coalesced["moves"] > 1
        assert coalesced["solves"] == 1  # at the last pose: its mesh is the engine's below
        for drag in (synchronous, coalesced):
            assert drag["mesh_vs_engine"] < 1e-5 and drag["constraint_miss"] < 1e-5
        assert case["facts"]["libigl"]["constraint_miss"] < 1e-9


def test_convergence_answers_follow_from_the_curves(run):
    result, _, _ = run
    convergence = result["convergence"]
    if "skipped" in convergence:
        pytest.skip(convergence["skipped"])
    target = {t["target"]: t for t in result["targets"]}[
        "ARAP iterations to libigl's 100-iteration accuracy ≤ 25"
    ]
    for name, problem in convergence.items():
        assert len(problem["libigl"]) == 100
        assert problem["libigl_reference"] == problem["libigl"][-1]
        counts, values = problem["project_iterations"], problem["project"]
        assert len(counts) == len(values)
        reached = [k for k, v in zip(counts, values, strict=True) if v <= problem["libigl"][-1]]
        assert problem["iterations_to_reference"] == (reached[0] if reached else None)
        assert target["values"][name] == problem["iterations_to_reference"]


def test_printed_report_names_every_case(run):
    result, printed, _ = run
    assert "Targets" in printed and "Coalescing" in printed
    for case in result["cases"]:
        assert case["name"] in printed


def test_a_case_without_the_modifier_says_it_was_not_measured(run):
    result, printed, _ = run
    assert "Blender modifier not measured" not in printed
    focused = copy.deepcopy(result)
    del focused["cases"][0]["facts"]["blender"]  # as in a run of the project's phases only
    lines = report.render(focused).splitlines()
    name = focused["cases"][0]["name"]
    (line,) = [line for line in lines if line.startswith(f"{name}: ")]
    assert "Blender modifier not measured" in line and "NO SOLUTION" not in line


def test_the_printed_tables_are_the_json_rendered(run):
    _, printed, out = run
    again = run_python("-m", "bench", "--report", out, cwd=ROOT, timeout=60)
    assert again.returncode == 0, again.stderr[-2000:]
    # Blender 5.3 logs a colour-management line to stdout before the report.
    assert again.stdout in printed


def test_a_focused_run_measures_the_chosen_phases_beside_a_backend(tmp_path):
    """``--phases`` and ``--compare-backend``: only the chosen phases, each auto phase paired
    with the same phase on cholmod, and their quotients recomputed from the raw samples."""
    out = tmp_path / "focused.json"
    phases = ("blender.bind", "project*.bind_naive", "project*.targets_naive")
    done = run_python(
        "-m", "bench", "--sizes", 300, "--no-scan", "--no-convergence", "--no-memory",
        "--repeats", 2, "--fast-repeats", 2, "--bind-repeats", 1,
        "--compare-backend", "cholmod", "--phases", *phases, "--out", out,
        cwd=ROOT, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    (case,) = result["cases"]
    assert set(case["phases"]) == {
        "blender.bind", "project.bind_naive", "project.targets_naive",
        "project@cholmod.bind_naive", "project@cholmod.targets_naive",
    }  # fmt: skip
    assert case["facts"]["project"]["bind_naive"]["backend"] == "supernodal"
    assert case["facts"]["project@cholmod"]["bind_naive"]["backend"] == "cholmod"
    for phase in ("bind_naive", "targets_naive"):
        ours, theirs = (
            case["phases"][f"project.{phase}"],
            case["phases"][f"project@cholmod.{phase}"],
        )
        quotients = [a / b for a, b in zip(ours["samples_s"], theirs["samples_s"], strict=False)]
        key = report.ratio_key(f"project.{phase}", f"project@cholmod.{phase}")
        assert case["ratios"][key] == pytest.approx(statistics.median(quotients), rel=1e-12)
    assert "auto ÷ cholmod" in done.stdout


def test_the_large_tier_measures_its_phases_and_judges_its_targets(run):
    result, _, _ = run
    large = result["large"]
    assert result["meta"]["large"] == LARGE_SIZE and large["kind"] == "tube"
    assert set(large["phases"]) == set(bench_run.LARGE_PHASES)
    assert all("peak_mb" not in entry for entry in large["phases"].values())
    for method in ("arap", "subspace"):
        drag = large["facts"]["project"][f"update_{method}"]
        # The drag's shape, not compared with a converged solve of the whole mesh there.
        assert drag["result"] == "interactive" and "from_converged" not in drag
        assert drag["constraint_miss"] < 1e-5
    by_name = {target["target"]: target for target in result["targets"]}
    for name, phase, _ in report.LARGE_TARGETS:
        assert by_name[name]["values"] == {large["name"]: large["phases"][phase]["median_s"]}


def test_large_tier_targets_are_its_medians_in_seconds():
    from bench.__main__ import options_from

    options, _ = options_from(["--quick", "--large"])
    assert options.large and not options_from(["--quick"])[0].large
    tier = {
        "name": "tube-1000k",
        "phases": {
            "project.bind_arap": {"median_s": 30.0},
            "project.update_arap": {"median_s": 0.2},
        },
    }
    by_name = {t["target"]: t for t in report.targets([], {}, (), tier)}
    bind = by_name["large tier: arap bind ≤ 60 s"]
    update = by_name["large tier: arap drag update ≤ 50 ms"]
    assert bind["values"] == {"tube-1000k": 30.0} and bind["met"] is True
    assert update["values"] == {"tube-1000k": 0.2} and update["met"] is False
    without = {t["target"]: t for t in report.targets([], {}, ())}
    assert without["large tier: arap bind ≤ 60 s"]["met"] is None


def test_targets_of_a_focused_run_without_the_bind_phases_of_a_scan():
    scan = {"name": "igea", "kind": "scan", "vertices": 134_345, "ratios": {}, "phases": {}}
    by_name = {t["target"]: t for t in report.targets([scan], {}, ())}
    memory = by_name["peak memory, arap bind of the scan ≤ 2 GB (MiB)"]
    assert memory["values"] == {} and memory["met"] is None


def test_the_scan_binds_memory_targets_have_their_own_limits():
    peaks = {"project.bind_arap": 1500.0, "project.bind_subspace": 1500.0}
    phases = {phase: {"median_s": 1.0, "peak_mb": peak} for phase, peak in peaks.items()}
    scan = {"name": "igea", "kind": "scan", "vertices": 134_345, "ratios": {}, "phases": phases}
    by_name = {t["target"]: t for t in report.targets([scan], {}, ())}
    assert by_name["peak memory, arap bind of the scan ≤ 2 GB (MiB)"]["met"] is True
    reduced = by_name["peak memory, arap bind with the reduced model of the scan ≤ 1 GB (MiB)"]
    assert reduced["values"] == {"igea": 1500.0} and reduced["met"] is False


def test_interactive_shape_rows_compare_a_drag_with_the_converged_solve(run):
    from bench import convergence, interactive_shape

    result, printed, _ = run
    rows = result["interactive_shape"]
    expected = [case["name"] for case in result["cases"]]
    expected += [name for name in convergence.QUICK_MODELS if convergence.model(name) is not None]
    models = ("iterations", "subspace")
    assert [(row["case"], row["drag_model"]) for row in rows] == [
        (name, model) for name in expected for model in models
    ]
    for row in rows:
        assert row["steps"] == interactive_shape.DRAG_STEPS and row["result"] == "interactive"
        assert row["distance"] > 0.0 and row["step_median_s"] > 0.0
        # The converged solve starts from the interactive shape and never raises its energy.
        assert row["energy_ratio"] >= 1.0 - 1e-9
    targets = {t["target"]: t for t in result["targets"]}
    for model, named in zip(models, ("", ", reduced model"), strict=True):
        target = targets[
            f"ARAP interactive shape after a drag{named}: energy ≤ "
            f"{report.INTERACTIVE_ENERGY_LIMIT:g} × converged"
        ]
        assert target["values"] == {
            row["case"]: row["energy_ratio"] for row in rows if row["drag_model"] == model
        }
    assert "ARAP interactive shape after a drag" in printed


def test_refinement_rows_follow_a_drag_to_its_converged_shape(run):
    from bench import refinement

    result, printed, _ = run
    rows = result["refinement"]
    assert [row["case"] for row in rows] == [case["name"] for case in result["cases"]]
    for row in rows:
        assert row["result"] == "refined" and row["slices"] >= 1
        assert row["steps"] == refinement.DRAG_STEPS
        # The shown shape reaches the result at the latest when the result is written.
        assert 0.0 < row["shown_close_s"] <= row["refine_s"]
        assert row["distance_from_cold"] <= 10 * 1e-5  # the refinement is the cold solve
    by_name = {t["target"]: t for t in result["targets"]}
    shown = by_name[
        f"ARAP refinement after a drag: shown within 0.1% of it ≤ {report.REFINEMENT_LIMIT_S:g} s"
    ]
    slice_target = by_name[f"ARAP refinement: longest slice ≤ {report.SLICE_LIMIT_MS:.1f} ms"]
    # The quick run's tubes are below the size the targets judge.
    for target in (shown, slice_target):
        assert target["values"] == {} and target["met"] is None
    assert f"ARAP refinement after a drag of {refinement.DRAG_STEPS} interactive steps" in printed


def test_refinement_targets_judge_the_tubes_from_the_target_size():
    row = {"case": "tube-100k", "vertices": 100_149, "shown_close_s": 2.5, "longest_slice_s": 0.04}
    small = dict(row, case="tube-10k", vertices=10_033, shown_close_s=99.0)
    by_name = {t["target"]: t for t in report.targets([], {}, (), refinement=[small, row])}
    shown = by_name[
        f"ARAP refinement after a drag: shown within 0.1% of it ≤ {report.REFINEMENT_LIMIT_S:g} s"
    ]
    slice_target = by_name[f"ARAP refinement: longest slice ≤ {report.SLICE_LIMIT_MS:.1f} ms"]
    assert shown["values"] == {"tube-100k": 2.5} and shown["met"] is True
    assert slice_target["values"] == {"tube-100k": pytest.approx(40.0)}
    assert slice_target["met"] is False


def test_a_drags_poses_are_rigid_motions_of_the_handle_ending_at_the_motion():
    from bench import interactive_shape, meshes

    case = meshes.tube(400)
    rest = case.vertices[case.handle]
    poses = list(interactive_shape.poses(case, steps=6))
    assert len(poses) == 6
    np.testing.assert_allclose(poses[-1], case.targets, atol=1e-12)
    distances = np.linalg.norm(rest[:, None] - rest[None], axis=2)
    centers = [rest.mean(axis=0)]
    for pose in poses:
        np.testing.assert_allclose(np.linalg.norm(pose[:, None] - pose[None], axis=2), distances)
        centers.append(pose.mean(axis=0))
    # The centroid moves the same share of the way at every step.
    steps = np.diff(centers, axis=0)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)
