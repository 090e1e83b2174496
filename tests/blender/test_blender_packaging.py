"""Build the extension zip, install it into a fresh Blender user folder, and use it."""

import json
import os
import sys
from pathlib import Path

import pytest

from tests.subprocesses import run_python

ROOT = Path(__file__).resolve().parents[2]
PROBE = Path(__file__).with_name("extension_probe.py")
PACKAGE = "bl_ext.user_default.laplace_deform"
# Builds the zip, fetching the wheels the manifest lists.
pytestmark = [pytest.mark.slow, pytest.mark.network]


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    output = tmp_path_factory.mktemp("dist")
    result = run_python(
        ROOT / "scripts" / "build_extension.py",
        "--platform",
        "current",
        "--output-dir",
        output,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    zips = list(output.glob("laplace_deform-*.zip"))
    assert len(zips) == 1, result.stdout
    return zips[0]


def test_built_zip_holds_only_the_addon_and_this_platforms_wheels(built_zip):
    import zipfile

    names = zipfile.ZipFile(built_zip).namelist()
    top_level = {name.split("/")[0] for name in names}
    assert top_level == {
        "__init__.py",
        "blender_manifest.toml",
        "laplace_addon",
        "wheels",
        "README.md",
        "LICENSE",
    }
    wheels = [name for name in names if name.startswith("wheels/")]
    assert any(name.startswith("wheels/scipy-") and "-cp311-" in name for name in wheels)
    assert any(name.startswith("wheels/scipy-") and "-cp313-" in name for name in wheels)
    assert any(name.startswith("wheels/cholespy-") and "-cp312-abi3-" in name for name in wheels)
    if sys.platform != "darwin" or os.uname().machine == "arm64":  # macOS x86_64: 3.11 only
        for python in ("-cp311-", "-cp313-"):
            assert sum(name.startswith("wheels/cvxopt-") and python in name for name in wheels) == 1
    assert not any("numpy" in name for name in names)
    assert not any("__pycache__" in name for name in names)


def run_probe(built_zip, tmp_path, *options):
    """Run ``extension_probe.py`` in a fresh interpreter and Blender user folder.

    Returns (its report, the process result, the user folder).
    """
    user_resources = tmp_path / "blender-user"
    result = run_python(
        "-I", PROBE, built_zip, *options,
        cwd=tmp_path, environment={"BLENDER_USER_RESOURCES": str(user_resources)}, path=None,
    )  # fmt: skip
    lines = [line for line in result.stdout.splitlines() if line.startswith("RESULT ")]
    assert result.returncode == 0 and lines, result.stdout[-3000:] + result.stderr[-3000:]
    return json.loads(lines[-1].removeprefix("RESULT ")), result, user_resources


def test_installed_extension_is_enabled_uses_its_wheels_and_deforms(built_zip, tmp_path):
    report, result, user_resources = run_probe(built_zip, tmp_path)

    assert report["preloaded"] == []
    # package_install_files reports success even when enabling failed: check it is enabled.
    assert PACKAGE in report["enabled"], result.stdout[-3000:]
    extension_root = user_resources.resolve()
    for module in ("scipy", "cholespy", "cvxopt", "laplace_addon"):
        assert Path(report[module]).resolve().is_relative_to(extension_root), (
            module,
            report[module],
        )
    assert report["naive_bind_backend"] == "supernodal"  # cvxopt's, from the extension
    assert report["api"]["backend"] == "cholmod"  # arap: its solves dominate
    assert report["api"]["tip_dz"] == pytest.approx(1.0, abs=1e-5)
    assert report["api"]["max_residual"] < 1e-5
    # No top-level module or sys.path entry of ours: Preferences shows no policy warning.
    assert report["warnings"] == {}
    assert report["live"]["backend"] == "superlu"  # from the installed add-on's preferences
    assert report["live"]["tip_dz"] == pytest.approx(0.5, abs=1e-5)
    assert report["after_disable"] == {
        "enabled": False,
        "settings": False,
        "script_alias": False,
        "handlers": 0,
    }


def test_the_samples_build_inside_blender_with_the_installed_extension(built_zip, tmp_path):
    # As `blender -b --python samples/build_scenes.py -- --out DIR` in the user's Blender:
    # a fresh empty file per scene keeps the extension enabled (read_factory_settings
    # would disable it and bind with the checkout's add-on), and its CHOLMOD binds.
    out = tmp_path / "samples"
    report, result, _ = run_probe(built_zip, tmp_path, "--build-samples", ROOT, out)
    assert report["samples_exit"] == 0
    assert report["samples"] == {
        "enabled": True,
        "bound_by_extension": True,
        "backend": "cholmod",
        "saved": True,
    }
    assert "subclassing" not in result.stdout + result.stderr


def test_exiting_with_the_extension_enabled_prints_no_error(built_zip, tmp_path):
    # The bpy module unregisters enabled extensions at exit, and so does the add-on's
    # own atexit hook: whichever comes second must find nothing left to undo.
    report, result, _ = run_probe(built_zip, tmp_path, "--exit-enabled")
    assert PACKAGE in report["enabled"] and report["api"]["tip_dz"] == pytest.approx(1.0, abs=1e-5)
    assert "Traceback" not in result.stderr and "Error" not in result.stderr, result.stderr[-3000:]
