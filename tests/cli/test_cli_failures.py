"""Writes that fail, readers that leave, numbers that overflow: nothing lost, one stderr line."""

import os
import resource
import signal
import subprocess
import sys

import pytest

from laplace_addon.cli import main as cli_main
from laplace_addon.cli.mesh_files import MeshSource
from tests.subprocesses import REPOSITORY

from .helpers import obj_bytes, run_cli
from .test_cli_run import no_files_but, ok, single_error


def small_file_limit():
    # Writes past 4 KB fail with EFBIG instead of killing the process.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))


def motion(case):
    return ["--anchors", case["anchors"], "--handle", case["handle"], "--translate", "0", "0", "1"]


@pytest.mark.parametrize("suffix", [".ply", ".stl", ".blend", ".obj"])
def test_a_short_write_is_detected_and_the_input_is_kept(tube_case, suffix):
    case = tube_case
    source = case["dir"] / f"tube{suffix}"
    ok(run_cli(case["mesh"], "-o", source, *motion(case)))
    before = source.read_bytes()
    assert len(before) > 4096
    # Output equal to input, under a file-size limit that truncates every write.
    from tests.subprocesses import run_python

    result = run_python(
        "-m", "laplace_addon", "deform", source, "-o", source, *motion(case),
        preexec_fn=small_file_limit,
    )  # fmt: skip
    single_error(result, 3, "nothing written")
    assert source.read_bytes() == before
    no_files_but(case["dir"], *sorted({"tube.obj", "anchors.txt", "handle.txt", source.name}))


def test_a_failed_rename_puts_back_what_was_replaced(tube_case, monkeypatch, capsys):
    case = tube_case
    out = case["dir"] / "out"
    out.mkdir()
    second = case["dir"] / "second.obj"
    second.write_bytes(case["mesh"].read_bytes())
    (out / "tube.obj").write_bytes(b"old first\n")
    (out / "second.obj").write_bytes(b"old second\n")
    real_replace = cli_main.os.replace
    calls = []

    def replace(source, target):
        calls.append(target)
        # The second output's move into place fails, after the first was replaced.
        if str(source).endswith(".partial.obj") and len(calls) > 2:
            raise PermissionError(13, "Permission denied", str(target))
        real_replace(source, target)

    monkeypatch.setattr(cli_main.os, "replace", replace)
    arguments = [case["mesh"], second, "-o", f"{out}/", *motion(case)]
    code = cli_main.main(["deform", *map(str, arguments)])
    assert code == 3
    assert "nothing written" in capsys.readouterr().err
    assert (out / "tube.obj").read_bytes() == b"old first\n"
    assert (out / "second.obj").read_bytes() == b"old second\n"
    no_files_but(out, "tube.obj", "second.obj")


@pytest.mark.parametrize("phase", ["writing", "renaming"])
def test_ctrl_c_during_the_write_is_one_line_exit_130_and_nothing_written(
    tube_case, monkeypatch, capsys, phase
):
    # A real SIGINT, sent by the process to itself in the middle of the batch's second
    # output: while it is half written, or after the first output was put in place.
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    case = tube_case
    out = case["dir"] / "out"
    out.mkdir()
    second = case["dir"] / "second.obj"
    second.write_bytes(case["mesh"].read_bytes())
    (out / "tube.obj").write_bytes(b"old first\n")
    (out / "second.obj").write_bytes(b"old second\n")
    real_write, real_replace = MeshSource.write, cli_main.os.replace
    writes, moves = [], []

    def write(source, positions, path, y_up=False):
        writes.append(path)
        if phase == "writing" and len(writes) == 2:
            path.write_bytes(b"v 0 0 0\n")  # a part of the file is on disk
            os.kill(os.getpid(), signal.SIGINT)
        real_write(source, positions, path, y_up=y_up)

    def replace(source, target):
        moves.append(target)
        # Moves: first output aside, first into place, second output aside, second into place.
        if phase == "renaming" and len(moves) == 4:
            os.kill(os.getpid(), signal.SIGINT)
        real_replace(source, target)

    monkeypatch.setattr(MeshSource, "write", write)
    monkeypatch.setattr(cli_main.os, "replace", replace)
    arguments = [case["mesh"], second, "-o", f"{out}/", *motion(case)]

    code = cli_main.main(["deform", *map(str, arguments)])

    captured = capsys.readouterr()
    assert code == 130
    assert captured.err == "laplace: error: interrupted; nothing written\n"
    assert captured.out == ""
    # Renaming: the interrupted fourth move, then the two replaced files put back.
    assert len(writes) == 2 and len(moves) == (6 if phase == "renaming" else 0)
    assert (out / "tube.obj").read_bytes() == b"old first\n"
    assert (out / "second.obj").read_bytes() == b"old second\n"
    no_files_but(out, "tube.obj", "second.obj")


def test_an_output_name_at_the_file_name_limit_is_written(tube_case, capsys):
    case = tube_case
    output = case["dir"] / ("a" * 240 + ".obj")  # 244 bytes; the limit is 255
    code = cli_main.main(["deform", str(case["mesh"]), "-o", str(output), *map(str, motion(case))])
    assert code == 0, capsys.readouterr().err
    assert output.is_file()


def test_a_closed_stdout_after_the_writes_is_no_error(tube_case):
    case = tube_case
    second = case["dir"] / "second.obj"
    second.write_bytes(case["mesh"].read_bytes())
    process = subprocess.Popen(
        [sys.executable, "-m", "laplace_addon", "deform", str(case["mesh"]), str(second),
         "-o", str(case["dir"] / "out") + "/", *map(str, motion(case))],
        cwd=REPOSITORY, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    process.stdout.close()  # as `| head -0` would: every print meets a closed pipe
    stderr = process.stderr.read().decode()
    assert process.wait(timeout=300) == 0, stderr
    assert stderr == ""
    assert (case["dir"] / "out" / "second.obj").is_file()


def test_non_finite_results_are_refused_in_one_line_without_warnings(tube_case):
    case = tube_case
    huge = case["dir"] / "huge.obj"
    huge.write_bytes(obj_bytes(case["vertices"] * 1e300, case["faces"]))
    result = run_cli(
        huge, "-o", case["dir"] / "out.obj", "--method", "naive", "--anchors", case["anchors"],
        "--handle", case["handle"], "--translate", "0", "0", "1.7e308", "--scale", "1e10",
    )  # fmt: skip
    single_error(result, 1, "non-finite")
    assert not (case["dir"] / "out.obj").exists()


def test_results_beyond_single_precision_are_refused_where_the_output_stores_it(tube_case):
    # 1e39 is finite in double precision: OBJ to OBJ writes it as text, while Blender,
    # through which every other output goes, would store it as infinite.
    case = tube_case
    move = (
        "--method", "naive", "--anchors", case["anchors"], "--handle", case["handle"],
        "--translate", "0", "0", "1e39",
    )  # fmt: skip
    result = run_cli(case["mesh"], "-o", case["dir"] / "out.ply", *move)
    single_error(result, 1, "beyond single precision (3.4e38), which a .ply output stores")
    assert not (case["dir"] / "out.ply").exists()
    ok(run_cli(case["mesh"], "-o", case["dir"] / "out.obj", *move))
    assert (case["dir"] / "out.obj").is_file()


def test_json_has_no_nan():
    report = {"energy": float("nan"), "iterations": 3, "max_residual": float("inf")}
    assert cli_main._json_safe(report) == {"energy": None, "iterations": 3, "max_residual": None}


def test_a_soft_weight_the_engine_refuses_is_one_line_exit_2(tube_case):
    result = run_cli(
        tube_case["mesh"], "-o", tube_case["dir"] / "o.obj", *motion(tube_case),
        "--soft-weight", "1e160",
    )  # fmt: skip
    single_error(result, 2, "--soft-weight: soft_weight must lie in")


def test_out_of_memory_is_one_line_exit_1_and_nothing_written(tube_case, monkeypatch, capsys):
    # What a bind too large for the machine raises: numpy's, or a factorization's, MemoryError.
    case = tube_case
    output = case["dir"] / "out.obj"

    class TooLarge:
        def __init__(self, *_args, **_kwargs):
            raise MemoryError

    monkeypatch.setattr(cli_main, "LaplacianDeformer", TooLarge)
    code = cli_main.main(["deform", *map(str, [case["mesh"], "-o", output, *motion(case)])])
    assert code == 1
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [
        f"laplace: error: {case['mesh']}: out of memory (arap); nothing written"
    ]
    assert captured.out == ""
    no_files_but(case["dir"], "tube.obj", "anchors.txt", "handle.txt")
