"""``python -m laplace_addon deform`` end to end, in a fresh interpreter per call.

Every format and selection kind, several handles, batches, exact OBJ vertex
order, and every bad input: exit code, one stderr line, no output file.
"""

import json

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, distortion
from laplace_addon.core.methods import arap as arap_method
from laplace_addon.io import transforms
from tests.meshes import shared_mesh_path as shared_mesh
from tests.meshes import tube
from tests.subprocesses import run_python

from .helpers import (
    blender_mesh,
    obj_bytes,
    read_obj_vertices,
    run_cli,
    write_blend,
)


def ok(result):
    assert result.returncode == 0, result.stderr
    return result


def single_error(result, code, message):
    """A failure: `code`, exactly one stderr line, and it says `message`."""
    assert result.returncode == code, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("laplace: error: ")
    assert message in lines[0], lines[0]
    assert result.stdout == ""


def no_files_but(directory, *expected):
    """Nothing but `expected` in `directory`: no output and no temporary left behind."""
    assert sorted(p.name for p in directory.iterdir()) == sorted(expected)


def test_obj_translate_keeps_anchors_hits_targets_and_only_rewrites_positions(tube_case):
    case = tube_case
    output = case["dir"] / "out" / "moved.obj"
    result = ok(
        run_cli(case["mesh"], "-o", output, "--anchors", case["anchors"],
                "--handle", case["handle"], "--translate", "0.5", "0", "0")
    )  # fmt: skip
    assert "tube.obj -> " in result.stdout and "1 x" not in result.stdout
    assert "288 vertices, arap" in result.stdout and "iterations" in result.stdout
    assert result.stderr == ""  # no progress bar when stderr is not a terminal
    moved = read_obj_vertices(output)
    rest, index = case["vertices"], case["index"]
    np.testing.assert_array_equal(moved[index[0]], rest[index[0]])
    np.testing.assert_allclose(moved[index[-1]], rest[index[-1]] + [0.5, 0, 0], atol=1e-12)
    middle = index[len(index) // 2]
    assert 0.05 < np.mean(moved[middle, 0] - rest[middle, 0]) < 0.45
    # The faces come out exactly as they went in.
    faces = [line for line in output.read_text().splitlines() if line.startswith("f ")]
    original = [line for line in case["mesh"].read_text().splitlines() if line.startswith("f ")]
    assert faces == original


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_cli_gives_the_engines_result(tube_case, method):
    case = tube_case
    output = case["dir"] / "twisted.obj"
    result = ok(
        run_cli(case["mesh"], "-o", output, "--anchors", case["anchors"], "--handle",
                case["handle"], "--rotate", "z", "60", "--method", method, "--json")
    )  # fmt: skip
    report = json.loads(result.stdout)
    rest, index = case["vertices"], case["index"]
    top = index[-1]
    rotation = transforms.about(
        transforms.rotation(transforms.axis_vector("z"), 60), rest[top].mean(axis=0)
    )
    deformer = LaplacianDeformer(rest, case["faces"], index[0], top, method=method)
    expected = deformer.deform(transforms.apply_affine(rotation, rest[top]))
    np.testing.assert_allclose(read_obj_vertices(output), expected, atol=1e-12)
    assert report["iterations"] == deformer.stats.iterations
    assert report["factorizations"] == deformer.stats.factorizations
    assert report["method"] == method and report["vertices"] == len(rest)
    assert report["handle_vertices"] == len(top) and report["anchor_vertices"] == len(index[0])
    assert report["max_residual"] < 1e-12
    for kind in distortion.KINDS:
        values = distortion.vertex_distortion(rest, expected, case["faces"], kind)
        assert report["distortion"][kind] == pytest.approx(distortion.summary(values), abs=1e-12)
    assert report["distortion"]["stretch"]["max"] > 0.01  # a twist of 60° strains the tube


def test_lse_solver_option_reaches_the_engine_and_the_report(tube_case):
    case = tube_case
    arguments = [case["mesh"], "--anchors", case["anchors"], "--handle", case["handle"],
                 "--rotate", "z", "60", "--method", "lse"]  # fmt: skip
    results = {}
    for solver in ("direct", "iterative"):
        output = case["dir"] / f"lse-{solver}.obj"
        result = ok(run_cli(*arguments, "-o", output, "--lse-solver", solver, "--json"))
        results[solver] = json.loads(result.stdout), read_obj_vertices(output)
    (direct, by_factor), (iterative, by_cg) = results["direct"], results["iterative"]
    assert (direct["lse_solver"], iterative["lse_solver"]) == ("direct", "iterative")
    assert direct["cg_iterations"] == 0 < iterative["cg_iterations"]
    assert iterative["factorizations"] == 1 < direct["factorizations"]
    np.testing.assert_allclose(by_cg, by_factor, atol=1e-8 * np.ptp(case["vertices"], axis=0).max())
    summary = ok(run_cli(*arguments, "-o", case["dir"] / "lse.obj", "--lse-solver", "iterative"))
    assert f"{iterative['cg_iterations']} CG iterations" in summary.stdout


def test_sel_and_def_files_of_our_own_tube(tube_case):
    """The Botsch–Sorkine formats without the shared meshes: region {1, 2}, anchors 0, handle 2."""
    case = tube_case
    rest, index = case["vertices"], case["index"]
    labels = np.ones(len(rest), dtype=int)
    labels[index[:4].ravel()] = 0  # the bottom four rings fixed
    labels[index[-1]] = 2
    labels[index[4:8].ravel()] = 0  # a fixed band: outside the region of interest it stays
    sel = case["dir"] / "tube.sel"
    sel.write_text("# per vertex status\n# 288 vertices\n" + "\n".join(map(str, labels)) + "\n")
    motion = case["dir"] / "tube.def"
    motion.write_text("# 4x4\n1 0 0 0.5\n0 1 0 0\n0 0 1 0.25\n0 0 0 1\n")
    output = case["dir"] / "sel.obj"
    result = ok(run_cli(case["mesh"], "-o", output, "--sel", sel, "--def", motion, "--json"))
    report = json.loads(result.stdout)
    assert report["roi_vertices"] == int((labels > 0).sum())
    assert report["anchor_vertices"] == int((labels == 0).sum())
    moved = read_obj_vertices(output)
    np.testing.assert_array_equal(moved[labels == 0], rest[labels == 0])
    np.testing.assert_allclose(moved[index[-1]], rest[index[-1]] + [0.5, 0, 0.25], atol=1e-12)
    assert np.abs(moved[index[12]] - rest[index[12]]).max() > 0.05


def test_bare_command_and_help():
    single_error(run_cli(), 2, "the following arguments are required")
    helped = run_cli("--help")
    assert (
        helped.returncode == 0 and "--sel FILE" in helped.stdout and "exit codes" in helped.stdout
    )


def test_several_handles_each_with_its_own_motion(tube_case):
    case = tube_case
    rest, index = case["vertices"], case["index"]
    middle = case["dir"] / "middle.txt"
    middle.write_text("\n".join(map(str, index[12])))
    output = case["dir"] / "two.obj"
    ok(
        run_cli(case["mesh"], "-o", output, "--anchors", case["anchors"],
                "--handle", case["handle"], "--translate", "0", "0", "1",
                "--handle", middle, "--scale", "0.5", "--method", "lse")
    )  # fmt: skip
    moved = read_obj_vertices(output)
    np.testing.assert_allclose(moved[index[-1]], rest[index[-1]] + [0, 0, 1], atol=1e-12)
    center = rest[index[12]].mean(axis=0)
    np.testing.assert_allclose(moved[index[12]], center + 0.5 * (rest[index[12]] - center))


def test_anchor_file_overlapping_the_handle_lets_the_handle_win(tube_case):
    case = tube_case
    index = case["index"]
    both = case["dir"] / "both.txt"
    both.write_text("\n".join(map(str, np.concatenate([index[0], index[-1]]))))
    output = case["dir"] / "o.obj"
    result = ok(
        run_cli(case["mesh"], "-o", output, "--anchors", both, "--handle", case["handle"],
                "--translate", "0", "0", "1", "--json", "--method", "naive")
    )  # fmt: skip
    report = json.loads(result.stdout)
    assert report["anchor_handle_overlap"] == len(index[-1])
    assert report["anchor_vertices"] == len(index[0])
    np.testing.assert_allclose(
        read_obj_vertices(output)[index[-1], 2], case["vertices"][index[-1], 2] + 1
    )


@pytest.mark.slow
def test_obj_order_with_unused_and_shuffled_vertices_survives_every_round_trip(tmp_path):
    """OBJ → OBJ keeps the text; OBJ → .blend → OBJ keeps the order (float32 inside Blender)."""
    vertices, faces, index = tube(rings=8, segments=8)
    order = np.random.default_rng(3).permutation(len(vertices))
    shuffled = np.empty_like(order)
    shuffled[order] = np.arange(len(order))
    loose = np.array([[9.0, 9.0, 9.0], [-9.0, 0.0, 1.0]])
    mesh = tmp_path / "shuffled.obj"
    mesh.write_bytes(obj_bytes(np.concatenate([vertices[order], loose]), shuffled[faces]))
    anchors, handle = tmp_path / "a.txt", tmp_path / "h.txt"
    anchors.write_text("\n".join(map(str, shuffled[index[0]])))
    handle.write_text("\n".join(map(str, shuffled[index[-1]])))
    motion = ["--anchors", anchors, "--handle", handle, "--translate", "0", "0.25", "0"]
    ok(run_cli(mesh, "-o", tmp_path / "direct.obj", *motion))
    ok(run_cli(mesh, "-o", tmp_path / "via.blend", *motion))
    back_motion = ["--anchors", anchors, "--handle", handle, "--translate", "0", "-0.25", "0"]
    ok(run_cli(tmp_path / "via.blend", "-o", tmp_path / "back.obj", *back_motion))
    direct = read_obj_vertices(tmp_path / "direct.obj")
    assert len(direct) == len(vertices) + 2
    np.testing.assert_array_equal(direct[-2:], loose)  # loose vertices stay, at rest
    np.testing.assert_allclose(direct[shuffled[index[-1]], 1], vertices[index[-1], 1] + 0.25)
    via, _ = blender_mesh(tmp_path / "via.blend")
    np.testing.assert_allclose(via, direct, atol=1e-5)
    back = read_obj_vertices(tmp_path / "back.obj")
    assert len(back) == len(direct)
    # Back at the start where the handle is; everything else at the naive solve.
    np.testing.assert_allclose(back[shuffled[index[-1]]], vertices[index[-1]], atol=1e-5)


@pytest.mark.slow
def test_ply_stl_and_blend_outputs_and_inputs(tube_case):
    case = tube_case
    rest, index = case["vertices"], case["index"]
    motion = [
        "--anchors",
        case["anchors"],
        "--handle",
        case["handle"],
        "--translate",
        "0",
        "0",
        "1",
    ]
    folder = case["dir"]
    ok(run_cli(case["mesh"], "-o", folder / "t.ply", *motion, "--method", "naive"))
    ply, polygons = blender_mesh(folder / "t.ply")
    assert polygons == len(case["faces"])
    np.testing.assert_allclose(ply[index[-1]], rest[index[-1]] + [0, 0, 1], atol=1e-5)
    np.testing.assert_allclose(ply[index[0]], rest[index[0]], atol=1e-6)
    # PLY in keeps the vertex order, so the same index files still apply.
    ok(run_cli(folder / "t.ply", "-o", folder / "t2.ply", *motion, "--method", "naive"))
    ply2, _ = blender_mesh(folder / "t2.ply")
    np.testing.assert_allclose(ply2[index[-1]], rest[index[-1]] + [0, 0, 2], atol=1e-5)
    ok(run_cli(folder / "t.ply", "-o", folder / "t.stl", *motion, "--method", "naive"))
    stl, _ = blender_mesh(folder / "t.stl")
    assert len(stl) == len(rest) and stl[:, 2].max() == pytest.approx(rest[:, 2].max() + 2, 1e-6)
    ok(run_cli(case["mesh"], "-o", folder / "t.blend", *motion, "--method", "naive"))
    blend, _ = blender_mesh(folder / "t.blend", "tube")
    np.testing.assert_allclose(blend, ply, atol=1e-6)


@pytest.fixture
def tube_blend(tube_case):
    case = tube_case
    index = case["index"]
    path = write_blend(
        case["dir"] / "scene.blend",
        case["vertices"],
        case["faces"],
        {"fixed": index[0], "tip": index[-1]},
    )
    return {**case, "blend": path}


def test_blend_with_vertex_group_names_keeps_the_scene(tube_blend):
    case = tube_blend
    rest, index = case["vertices"], case["index"]
    output = case["dir"] / "deformed.blend"
    result = ok(
        run_cli(case["blend"], "--object", "Tube", "-o", output, "--anchors", "fixed",
                "--handle", "tip", "--rotate", "x", "30", "--json")
    )  # fmt: skip
    report = json.loads(result.stdout)
    assert report["object"] == "Tube" and report["handle_vertices"] == len(index[-1])
    deformed, _ = blender_mesh(output, "Tube")
    rotation = transforms.about(
        transforms.rotation([1.0, 0.0, 0.0], 30), rest[index[-1]].mean(axis=0)
    )
    np.testing.assert_allclose(
        deformed[index[-1]], transforms.apply_affine(rotation, rest[index[-1]]), atol=1e-5
    )
    np.testing.assert_allclose(deformed[index[0]], rest[index[0]], atol=1e-6)
    other, _ = blender_mesh(output, "Other")  # the rest of the scene is still there
    assert len(other) == 0


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--anchors", "fixed", "--handle", "tip", "--scale", "2"], "several meshes (Other, Tube)"),
        (["--object", "Nope", "--anchors", "fixed", "--handle", "tip", "--scale", "2"],
         "no mesh object 'Nope'"),
        (["--object", "Tube", "--anchors", "fixed", "--handle", "tap", "--scale", "2"],
         "handle 'tap' is neither a file nor a vertex group of 'Tube' (groups: fixed, tip, empty)"),
        (["--object", "Tube", "--anchors", "empty", "--handle", "tip", "--scale", "2"],
         "anchors vertex group 'empty' is empty"),
    ],
)  # fmt: skip
def test_blend_bad_selection(tube_blend, arguments, message):
    output = tube_blend["dir"] / "never.blend"
    single_error(run_cli(tube_blend["blend"], "-o", output, *arguments), 1, message)
    assert not output.exists()


def test_batch_binds_each_input_once_and_writes_into_the_directory(tube_case):
    case = tube_case
    second = case["dir"] / "second.obj"
    second.write_bytes(case["mesh"].read_bytes())
    out = case["dir"] / "batch"
    result = ok(
        run_cli(case["mesh"], second, "-o", f"{out}/", "--anchors", case["anchors"],
                "--handle", case["handle"], "--translate", "0", "0", "1", "--json")
    )  # fmt: skip
    reports = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["output"] for r in reports] == [str(out / "tube.obj"), str(out / "second.obj")]
    assert all(r["factorizations"] == 1 for r in reports)
    np.testing.assert_array_equal(
        read_obj_vertices(out / "tube.obj"), read_obj_vertices(out / "second.obj")
    )


def test_progress_bar_on_request(tube_case):
    case = tube_case
    result = ok(
        run_cli(case["mesh"], "-o", case["dir"] / "p.obj", "--anchors", case["anchors"],
                "--handle", case["handle"], "--rotate", "z", "90", "--progress")
    )  # fmt: skip
    assert "]  10%  binding 288 vertices (arap)" in result.stderr
    assert "ARAP to convergence (at most 200 Newton iterations)" in result.stderr
    assert "solved in" in result.stderr


# Bad input: exit code, one clear line, and no output ---------------------------------


def bad_mesh_cases(folder, vertices, faces):
    nan_mesh = folder / "nan.obj"
    text = obj_bytes(vertices, faces).replace(b"v ", b"v nan ", 1).replace(b"nan 1", b"nan", 1)
    nan_mesh.write_bytes(text)
    garbage = folder / "garbage.obj"
    garbage.write_bytes(b"this is not a mesh\n")
    garbage_ply = folder / "garbage.ply"
    garbage_ply.write_bytes(b"ply\nformat nonsense\n\x00\x01")
    return nan_mesh, garbage, garbage_ply


@pytest.mark.slow
def test_every_bad_input_fails_cleanly(tube_case):
    case = tube_case
    folder = case["dir"]
    nan_mesh, garbage, garbage_ply = bad_mesh_cases(folder, case["vertices"], case["faces"])
    empty = folder / "empty.txt"
    empty.write_text("# nothing selected\n")
    short_sel = folder / "short.sel"
    short_sel.write_text("# labels\n0\n2\n")
    pair = folder / "pair.txt"
    pair.write_text("0\n1\n")
    nan_def = folder / "nan.def"
    nan_def.write_text("1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    out = folder / "out.obj"
    anchors, handle = case["anchors"], case["handle"]
    move = ["--anchors", anchors, "--handle", handle, "--translate", "0", "0", "1"]
    cases = [
        ([folder / "absent.obj", "-o", out, *move], 1, "absent.obj: no such file"),
        ([garbage, "-o", out, *move], 1, "garbage.obj has no vertices"),
        ([garbage_ply, "-o", out, *move], 1, "garbage.ply"),
        ([nan_mesh, "-o", out, *move], 1, "non-finite"),
        ([case["mesh"], "-o", out, "--anchors", anchors, "--handle", empty, "--scale", "2"],
         1, "lists no vertex"),
        ([case["mesh"], "-o", out, "--sel", short_sel, "--scale", "2"],
         1, "2 labels for a mesh of 288 vertices"),
        ([case["mesh"], "-o", out, "--sel", short_sel, "--def", nan_def], 1, "NaN"),
        ([case["mesh"], "-o", out, "--anchors", "fixed", "--handle", handle, "--scale", "2"],
         1, "anchors fixed: no such file (vertex-group names need a .blend input)"),
        ([case["mesh"], "-o", out, "--handle", pair, "--scale", "2", "--method", "lse"],
         1, "method 'lse' needs at least three non-collinear"),
        ([case["mesh"], "-o", out, *move, "--method", "magic"], 2, "invalid choice: 'magic'"),
        ([case["mesh"], "-o", out, *move[:4], "--translate", "0", "nan", "0"],
         2, "not a finite number"),
        ([case["mesh"], "-o", folder / "anchors.txt" / "x.obj", *move],
         3, "cannot write output"),
    ]  # fmt: skip
    before = sorted(p.name for p in folder.iterdir())
    for arguments, code, message in cases:
        single_error(run_cli(*arguments), code, message)
        no_files_but(folder, *before)


def test_a_bad_input_in_a_batch_writes_nothing(tube_case):
    case = tube_case
    folder = case["dir"]
    short = folder / "short.obj"
    short.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    out = folder / "batch"
    result = run_cli(case["mesh"], short, "-o", out, "--anchors", case["anchors"],
                     "--handle", case["handle"], "--translate", "0", "0", "1")  # fmt: skip
    single_error(result, 1, "does not exist (the mesh has 3 vertices")
    assert not out.exists() or not any(out.iterdir())


# The Botsch–Sorkine 2008 benchmark, with its own .sel and .def -----------------------


@pytest.mark.shared
@pytest.mark.parametrize(("case", "method"), [("bar", "arap"), ("cylinder", "lse")])
def test_botsch_sorkine_case_end_to_end(tmp_path, case, method):
    mesh = shared_mesh(f"obj_from_off/botsch08_{case}.obj")
    sel, motion = shared_mesh(f"botsch08_{case}.sel"), shared_mesh(f"botsch08_{case}.def")
    output = tmp_path / f"{case}.obj"
    result = ok(run_cli(mesh, "-o", output, "--sel", sel, "--def", motion, "--method", method,
                        "--json"))  # fmt: skip
    report = json.loads(result.stdout)
    rest = read_obj_vertices(mesh)
    labels = np.loadtxt(sel, comments="#")
    matrix = np.loadtxt(motion, comments="#")
    deformed = read_obj_vertices(output)
    handle = labels == 2
    np.testing.assert_allclose(
        deformed[handle], transforms.apply_affine(matrix, rest[handle]), atol=1e-9
    )
    np.testing.assert_array_equal(deformed[labels == 0], rest[labels == 0])
    assert report["roi_vertices"] == int((labels > 0).sum())
    assert report["max_residual"] < 1e-9
    # A smooth result: no edge of the free region stretched to many times its rest length.
    faces = (
        np.array(
            [line.split()[1:4] for line in mesh.read_text().splitlines() if line.startswith("f ")],
            dtype=np.int64,
        )
        - 1
    )
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    ratio = np.linalg.norm(np.diff(deformed[edges], axis=1), axis=2) / np.linalg.norm(
        np.diff(rest[edges], axis=1), axis=2
    )
    assert np.median(ratio) == pytest.approx(1.0, abs=0.1) and ratio.max() < 5


def test_obj_to_obj_never_imports_bpy(tube_case):
    """The pure modules and the OBJ path run without Blender (fast start, usable anywhere)."""
    case = tube_case
    script = (
        "import sys\n"
        "from laplace_addon.cli import main, options, progress\n"
        "from laplace_addon.io import console, obj_text, selection_files, transforms\n"
        f"code = main.main(['deform', {str(case['mesh'])!r}, '-o', {str(case['dir'] / 'p.obj')!r},"
        f" '--anchors', {str(case['anchors'])!r}, '--handle', {str(case['handle'])!r},"
        " '--scale', '2'])\n"
        "assert code == 0, code\n"
        "assert 'bpy' not in sys.modules, 'bpy was imported'\n"
    )
    result = run_python("-c", script)
    assert result.returncode == 0, result.stderr
    assert (case["dir"] / "p.obj").is_file()


@pytest.mark.slow
def test_y_up_converts_only_where_a_mesh_file_meets_a_blend(tube_case):
    case = tube_case
    rest, index = case["vertices"], case["index"]
    folder = case["dir"]
    motion = [
        "--anchors",
        case["anchors"],
        "--handle",
        case["handle"],
        "--translate",
        "0",
        "1",
        "0",
    ]
    ok(run_cli(case["mesh"], "-o", folder / "direct.obj", *motion, "--y-up"))
    direct = read_obj_vertices(folder / "direct.obj")
    np.testing.assert_allclose(direct[index[-1]], rest[index[-1]] + [0, 1, 0], atol=1e-12)
    ok(run_cli(case["mesh"], "-o", folder / "up.blend", *motion, "--y-up"))
    blend, _ = blender_mesh(folder / "up.blend", "tube")
    # File (x, y, z) is Blender (x, −z, y): the file's up axis y became Blender's z.
    np.testing.assert_allclose(blend, direct[:, [0, 2, 1]] * [1, -1, 1], atol=1e-5)
    # Out of the .blend again: back to the file's axes (the motion is in Blender's).
    blender_motion = ["--anchors", case["anchors"], "--handle", case["handle"],
                      "--translate", "0", "0", "-1"]  # fmt: skip
    ok(run_cli(folder / "up.blend", "-o", folder / "back.obj", *blender_motion, "--y-up"))
    np.testing.assert_allclose(read_obj_vertices(folder / "back.obj")[index[-1]],
                               rest[index[-1]], atol=1e-5)  # fmt: skip
    np.testing.assert_allclose(read_obj_vertices(folder / "back.obj")[index[0]],
                               rest[index[0]], atol=1e-5)  # fmt: skip


_SHAPE_KEY_READER = """
import sys, numpy as np, bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
keys = bpy.data.objects['Tube'].data.shape_keys
out = {}
for block in keys.key_blocks:
    co = np.empty(3 * len(block.data), dtype=np.float32)
    block.data.foreach_get('co', co)
    out[block.name] = co.reshape(-1, 3)
    out[block.name + '.value'] = block.value
    out[block.name + '.relative'] = block.relative_key.name
np.savez(sys.argv[2], **out)
"""


def test_blend_with_shape_keys_deforms_the_basis_into_a_laplace_key(tube_case):
    """As in Blender: the Basis is the rest shape, the result a key of its own, others on top."""
    case = tube_case
    rest, index = case["vertices"], case["index"]
    blend = write_blend(
        case["dir"] / "keyed.blend", rest, case["faces"],
        {"fixed": index[0], "tip": index[-1]}, shape_keys=True,
    )  # fmt: skip
    selection = ["--anchors", "fixed", "--handle", "tip", "--translate", "0", "0", "1.5"]
    output = case["dir"] / "keyed-out.blend"
    ok(run_cli(blend, "--object", "Tube", "-o", output, "--method", "naive", *selection))
    keys = case["dir"] / "keys.npz"
    result = run_python("-c", _SHAPE_KEY_READER, output, keys)
    assert result.returncode == 0, result.stderr[-2000:]
    keys = np.load(keys)
    np.testing.assert_allclose(keys["Basis"], rest, atol=1e-6)
    np.testing.assert_allclose(keys["Widen"], rest + np.array([0.4, 0.0, 0.0]), atol=1e-6)
    assert float(keys["Widen.value"]) == 0.5
    assert float(keys["Laplace.value"]) == 1.0 and str(keys["Laplace.relative"]) == "Basis"
    np.testing.assert_allclose(keys["Laplace"][index[-1]], rest[index[-1]] + [0, 0, 1.5], atol=1e-5)
    np.testing.assert_allclose(keys["Laplace"][index[0]], rest[index[0]], atol=1e-6)

    # A mesh file gets what Blender shows: the edit with the other keys blended on top.
    exported = case["dir"] / "keyed-out.obj"
    ok(run_cli(blend, "--object", "Tube", "-o", exported, "--method", "naive", *selection))
    shown = read_obj_vertices(exported)
    np.testing.assert_allclose(shown, keys["Laplace"] + [0.2, 0.0, 0.0], atol=1e-5)


def test_cli_default_arap_is_converged(tube_case, monkeypatch):
    # The reference: 1000 L-BFGS iterations of the engine on the same edit.
    case = tube_case
    output = case["dir"] / "bent.obj"
    ok(
        run_cli(case["mesh"], "-o", output, "--anchors", case["anchors"], "--handle",
                case["handle"], "--rotate", "y", "80", "--translate", "2", "0", "-1")
    )  # fmt: skip
    rest, index = case["vertices"], case["index"]
    top = index[-1]
    motion = transforms.translation([2.0, 0.0, -1.0]) @ transforms.about(
        transforms.rotation(transforms.axis_vector("y"), 80), rest[top].mean(axis=0)
    )
    monkeypatch.setattr(arap_method, "INTERACTIVE_ITERATIONS", 1000)
    reference = LaplacianDeformer(rest, case["faces"], index[0], top)
    expected = reference.deform(transforms.apply_affine(motion, rest[top]), interactive=True)
    diagonal = np.linalg.norm(np.ptp(rest, axis=0))
    error = np.linalg.norm(read_obj_vertices(output) - expected, axis=1).max()
    assert error <= 1e-3 * diagonal
    monkeypatch.setattr(arap_method, "INTERACTIVE_ITERATIONS", 10)
    dragged = reference.deform(
        transforms.apply_affine(motion, rest[top]), warm_start=False, interactive=True
    )
    assert np.linalg.norm(dragged - expected, axis=1).max() > 3 * error
