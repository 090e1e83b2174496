"""The reproduction scripts on the third-party meshes in ../shared/meshes (skipped without)."""

import json
from pathlib import Path

import pytest

from tests.subprocesses import run_python

REPOSITORY = Path(__file__).resolve().parents[1]
SHARED_MESHES = REPOSITORY.parent / "shared" / "meshes"

pytest.importorskip("bpy", reason="the reproduction scripts render with the bpy module")
pytestmark = [
    pytest.mark.shared,
    pytest.mark.slow,
    pytest.mark.skipif(
        not SHARED_MESHES.is_dir(),
        reason=f"third-party meshes not found in {SHARED_MESHES} (../shared is absent)",
    ),
]


def run(*arguments):
    result = run_python("-m", *arguments)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_report_figure_for_the_bunny(tmp_path):
    stdout = run("samples.report_figures", SHARED_MESHES, "--out", tmp_path, "--only", "bunny")
    for method in ("naive", "lse", "arap"):
        assert f"bunny {method:>5}: 3,485 vertices" in stdout
        assert (tmp_path / f"bunny_{method}.png").stat().st_size > 10_000
    assert (tmp_path / "bunny.png").is_file() and (tmp_path / "report_figures.png").is_file()


def test_botsch_sorkine_cylinder_table_and_sheet(tmp_path):
    stdout = run("samples.botsch_benchmark", SHARED_MESHES, "--out", tmp_path, "--only", "cylinder")
    rows = {row["method"]: row for row in json.loads((tmp_path / "benchmark.json").read_text())}
    assert sorted(rows) == ["arap", "lse", "naive"]
    for row in rows.values():
        assert row["vertices"] == 4802 and row["max_residual"] < 1e-9
        assert row["bind_seconds"] > 0 and row["solve_seconds"] > 0
    # The bend is a large rotation: the rigid-aware method stretches edges far less.
    assert rows["arap"]["edge_distortion_mean"] < 0.5 * rows["naive"]["edge_distortion_mean"]
    assert "| cylinder | arap | 4,802 |" in stdout
    assert (tmp_path / "benchmark.md").read_text().count("| cylinder |") == 3
    assert (tmp_path / "contact_sheet.png").stat().st_size > 10_000
