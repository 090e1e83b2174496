"""The command line's meaning: handle groups, motion order, outputs, and usage errors."""

import io

import numpy as np
import pytest

from laplace_addon.cli import options
from laplace_addon.cli.progress import Progress
from laplace_addon.core.options import OFFERED, DeformOptions
from laplace_addon.io.selection_files import SelectionError


def test_motion_options_attach_to_the_latest_handle_in_order(tmp_path):
    plan = options.parse(
        ["deform", "a.obj", "-o", "b.obj", "--anchors", "fixed.txt",
         "--handle", "tip.txt", "--rotate", "z", "90", "--translate", "1", "0", "0",
         "--handle", "side.txt", "--scale", "2"]
    )  # fmt: skip
    assert [handle.source for handle in plan.handles] == ["tip.txt", "side.txt"]
    assert [step.kind for step in plan.handles[0].steps] == ["rotate", "translate"]
    # Rotate about the centroid (1, 0, 0) first, then translate: (2, 0, 0) → (1, 1, 0) → (2, 1, 0).
    rest = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    moved = plan.handles[0].motion(rest)[:3] @ np.array([2.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved, [2.0, 1.0, 0.0], atol=1e-14)
    assert plan.outputs == [options.Path("b.obj")]
    assert plan.options == DeformOptions()


def test_sel_takes_the_motion_given_before_any_handle(tmp_path):
    motion = tmp_path / "m.def"
    motion.write_text("1 0 0 1\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    plan = options.parse(["deform", "a.obj", "--sel", "a.sel", "--def", str(motion), "-o", "o/"])
    assert plan.handles[0].source is None
    assert plan.handles[0].steps[0].kind == "matrix"
    assert plan.outputs == [options.Path("o/a.obj")]


def test_engine_options_pass_through():
    plan = options.parse(
        ["deform", "a.ply", "-o", "b.stl", "--handle", "h", "--translate", "0", "0", "1",
         "--method", "lse", "--weights", "uniform", "--soft-weight", "10", "--iterations", "3",
         "--tolerance", "0", "--backend", "superlu", "--no-scale-correction",
         "--lse-solver", "iterative", "--keep-negative-weights"]
    )  # fmt: skip
    assert plan.options == DeformOptions(
        method="lse",
        weights="uniform",
        constraints="soft",
        soft_weight=10.0,
        backend="superlu",
        max_iterations=3,
        tolerance=0.0,
        scale_correction=False,
        lse_solver="iterative",
        keep_negative_weights=True,
    )


def test_the_parser_offers_exactly_the_options_core_records_for_the_cli():
    # constraints has no flag of its own: --soft-weight asks for soft ones (above).
    assert set(options.engine_flags()) | {"constraints"} == set(OFFERED["cli"])


def test_an_option_the_engine_refuses_is_a_usage_error_naming_its_flag():
    with pytest.raises(options.UsageError, match=r"^--soft-weight: soft_weight must lie in"):
        options.parse(
            ["deform", "a.obj", "-o", "b.obj", "--handle", "h", "--translate", "0", "0", "1",
             "--soft-weight", "1e160"]
        )  # fmt: skip


def test_batch_outputs_go_into_the_directory(tmp_path):
    plan = options.parse(
        ["deform", "x/a.obj", "y/b.ply", "-o", str(tmp_path), "--format", ".blend",
         "--handle", "h", "--scale", "2"]
    )  # fmt: skip
    assert plan.outputs == [tmp_path / "a.blend", tmp_path / "b.blend"]


MOVE = ["--handle", "h", "--scale", "2"]


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (
            ["a.obj", "-o", "b.obj", "--translate", "0", "0", "1"],
            "--translate must follow",
        ),
        (["a.obj", "-o", "b.obj"], "nothing to move"),
        (["a.obj", "-o", "b.obj", "--handle", "h"], r"handle 1 \(h\) has no motion"),
        (["a.obj", "-o", "b.obj", "--sel", "s", "--handle", "h", "--scale", "2"], "--sel already"),
        (["a.off", "-o", "b.obj", "--handle", "h", "--scale", "2"], "unsupported format '.off'"),
        (["a.obj", "-o", "b.txt", "--handle", "h", "--scale", "2"], "unsupported format '.txt'"),
        (["a.obj", "-o", "b.obj", "--object", "X", "--handle", "h", "--scale", "2"], "--object"),
        (["a/x.obj", "b/x.obj", "-o", "out/", "--handle", "h", "--scale", "2"], "both be written"),
        (["a.obj", "-o", "b.obj", "--method", "magic", "--handle", "h", "--scale", "2"], "magic"),
        (["a.obj", "-o", "b.obj", "--handle", "h", "--scale", "0"], "not a positive number"),
        (["a.obj", "-o", "b.obj", "--handle", "h", "--translate", "0", "inf", "0"], "not a finite"),
        (["a.obj", "-o", "b.obj", "--handle", "h", "--rotate", "q", "10"], "rotation axis"),
        (["a.obj", "-o", "b.obj", "--handle", "h", "--rotate", "x", "nan"], "not a finite"),
        (
            ["a.obj", "-o", "b.obj", *MOVE, "--iterations", "0"],
            "less than 1",
        ),
        (
            ["a.obj", "-o", "b.obj", *MOVE, "--soft-weight", "-1"],
            "positive",
        ),
    ],
)
def test_usage_errors(arguments, message):
    with pytest.raises(options.UsageError, match=message):
        options.parse(["deform", *arguments])


def test_unreadable_def_file_is_a_bad_input(tmp_path):
    with pytest.raises(SelectionError, match="cannot read motion file"):
        options.parse(["deform", "a.obj", "-o", "b.obj", "--sel", "s", "--def", "absent.def"])


def test_progress_draws_only_when_enabled():
    quiet = io.StringIO()
    Progress(None, quiet).update(0.5, "half")  # a StringIO is not a terminal
    assert quiet.getvalue() == ""
    stream = io.StringIO()
    progress = Progress(True, stream, width=10)
    progress.update(0.5, "binding")
    assert stream.getvalue().startswith("\r[#####·····]  50%  binding")
    progress.clear()
    assert stream.getvalue().endswith("\r")
    assert stream.getvalue().rsplit("\r", 2)[-2].strip() == ""


def test_progress_keeps_its_clock_running_during_a_long_call():
    import time

    stream = io.StringIO()
    progress = Progress(True, stream, width=10)
    with progress.during(0.1, "binding", interval=0.01):
        time.sleep(0.1)
    assert stream.getvalue().count("binding") >= 3  # redrawn while the block ran
    drawn = stream.getvalue().count("\r")
    time.sleep(0.05)
    assert stream.getvalue().count("\r") == drawn  # and not after it
