"""Solver backends: agreement, the per-system choice of auto and its fallbacks, failures."""

import builtins
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from laplace_addon.core import (
    LaplacianDeformer,
    cotangent_laplacian,
    factorize,
    resolve_backend,
    solvers,
)
from laplace_addon.core.systems import ReducedSystem
from tests.meshes import icosphere, tube

SHARED_MESHES = Path(__file__).resolve().parents[2].parent / "shared" / "meshes"
CONCRETE = ["supernodal", "cholmod", "superlu"]


def spd_system():
    vertices, faces = icosphere(3)
    laplacian = cotangent_laplacian(vertices, faces)
    return (laplacian @ laplacian + sp.identity(len(vertices)) * 1e-3).tocsr(), vertices


@pytest.mark.parametrize("backend", CONCRETE)
def test_backend_solves_three_right_hand_sides(backend):
    matrix, vertices = spd_system()
    solution = factorize(matrix, backend).solve(vertices)
    assert solution.shape == vertices.shape
    assert abs(matrix @ solution - vertices).max() <= 1e-10 * abs(vertices).max()


def test_backends_agree():
    matrix, vertices = spd_system()
    superlu = factorize(matrix, "superlu").solve(vertices)
    for backend in ("supernodal", "cholmod"):
        solution = factorize(matrix, backend).solve(vertices)
        assert abs(solution - superlu).max() <= 1e-8 * abs(superlu).max()


@pytest.mark.shared
def test_supernodal_agrees_on_a_scan_with_many_right_hand_sides():
    """libigl's bunny's cotangent Laplacian, one vertex anchored: 12 right-hand sides, and 1."""
    from bench.meshes import read_mesh

    path = SHARED_MESHES / "libigl_bunny.off"
    if not path.is_file():
        pytest.skip(f"needs the third-party mesh {path} (see ../shared/README.md)")
    vertices, faces = read_mesh(path)
    laplacian = cotangent_laplacian(vertices, faces).tocsr()
    free = np.arange(1, len(vertices))  # one vertex anchored makes the rest SPD
    block = laplacian[free][:, free]
    rhs = np.random.default_rng(7).standard_normal((len(free), 12))
    reference = factorize(block, "cholmod").solve(rhs)
    solution = factorize(sp.tril(block), "supernodal").solve(rhs)
    assert solution.shape == rhs.shape
    assert abs(solution - reference).max() <= 1e-9 * abs(reference).max()
    assert abs(block @ solution - rhs).max() <= 1e-9 * abs(rhs).max()
    column = factorize(block, "supernodal").solve(rhs[:, 0])
    assert column.shape == (len(free),)
    np.testing.assert_allclose(column, solution[:, 0], rtol=0, atol=1e-12 * abs(column).max())


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_deformations_agree_across_backends(method):
    vertices, faces, index = tube(rings=20, segments=12)
    targets = vertices[index[-1]] + [0.3, 0.2, 0.5]
    results = [
        LaplacianDeformer(
            vertices, faces, index[0], index[-1], method=method, backend=backend
        ).deform(targets)
        for backend in ("supernodal", "cholmod", "superlu")
    ]
    for result in results[:2]:
        assert abs(result - results[2]).max() <= 1e-8


@pytest.mark.parametrize("backend", CONCRETE)
def test_singular_matrix_is_a_value_error(backend):
    singular = sp.csr_matrix(np.diag([1.0, 2.0, 0.0, 3.0]))
    with pytest.raises(ValueError, match=r"positive definite|singular"):
        factorize(singular, backend)


@pytest.mark.parametrize("backend", ["supernodal", "cholmod"])
def test_cholesky_rejects_an_indefinite_matrix(backend):
    with pytest.raises(ValueError, match="not positive definite"):
        factorize(-sp.identity(4, format="csr"), backend)


def test_supernodal_failure_prints_nothing(capfd):
    with pytest.raises(ValueError, match="not positive definite"):
        factorize(sp.csr_matrix(np.diag([1.0, -2.0, 3.0])), "supernodal")
    assert capfd.readouterr() == ("", "")


def hide(monkeypatch, *packages):
    """Make importing each of `packages` (and their submodules) fail, as when not installed."""
    real_import = builtins.__import__

    def refuse(name, *args, **kwargs):
        if name.split(".")[0] in packages:
            raise ImportError(f"{name} hidden by the test")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", refuse)


@pytest.fixture
def cholespy_hidden(monkeypatch):
    hide(monkeypatch, "cholespy")
    assert not solvers.cholmod_available()


@pytest.fixture
def cvxopt_hidden(monkeypatch):
    hide(monkeypatch, "cvxopt")
    assert not solvers.supernodal_available()


def test_auto_factors_with_supernodal_and_solves_with_cholmod():
    assert resolve_backend("auto", "few") == "supernodal"
    assert resolve_backend("auto") == resolve_backend("auto", "many") == "cholmod"


def test_auto_binds_large_systems_with_cholmod():
    """From SUPERNODAL_BELOW unknowns AMD's fill costs more memory than cholespy's order."""
    assert resolve_backend("auto", "few", solvers.SUPERNODAL_BELOW - 1) == "supernodal"
    assert resolve_backend("auto", "few", solvers.SUPERNODAL_BELOW) == "cholmod"
    assert resolve_backend("supernodal", "many", 10**6) == "supernodal"  # asked for: kept
    large = sp.identity(solvers.SUPERNODAL_BELOW, format="csr")
    assert factorize(large, "auto", "few").name == "cholmod"
    assert factorize(large[1:, 1:], "auto", "few").name == "supernodal"


def test_auto_per_system_in_the_deformer():
    """Kept affine responses: naive is bound supernodal; ARAP's and LSE's solves stay cholmod."""
    vertices, faces, index = tube(rings=12, segments=8)
    groups = np.zeros(len(index[-1]), dtype=np.int64)
    expected = {"naive": "supernodal", "lse": "cholmod+supernodal", "arap": "cholmod"}
    for method, backends in expected.items():
        deformer = LaplacianDeformer(
            vertices, faces, index[0], index[-1], method=method, affine_groups=groups
        )
        assert deformer.stats.backend == backends
    plain = LaplacianDeformer(vertices, faces, index[0], index[-1], method="naive")
    assert plain.stats.backend == "cholmod"  # deform(targets) solves dominate


def counting_solves(monkeypatch):
    """Count the solves of every supernodal factor from here on."""
    calls = []
    real_solve = solvers.SupernodalFactorization.solve

    def solve(factorization, rhs):
        calls.append(np.shape(rhs))
        return real_solve(factorization, rhs)

    monkeypatch.setattr(solvers.SupernodalFactorization, "solve", solve)
    return calls


@pytest.mark.parametrize("method", ["naive", "lse"])
def test_live_updates_never_solve_on_a_supernodal_factor(method, monkeypatch):
    """Why auto may bind them supernodal: a live update is a product with the responses.

    LSE's scale correction re-solves its naive system at every update, so that
    one is cholespy's; its own factor is only solved at bind.
    """
    vertices, faces, index = tube(rings=12, segments=8)
    groups = np.zeros(len(index[-1]), dtype=np.int64)
    calls = counting_solves(monkeypatch)
    deformer = LaplacianDeformer(
        vertices, faces, index[0], index[-1], method=method, affine_groups=groups
    )
    assert "supernodal" in deformer.stats.backend and calls  # its bind solved the responses
    calls.clear()
    turn = np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 2.0]])
    moved = deformer.deform_affine(np.vstack([turn, [0.0, 0.0, 0.0, 1.0]])[None])
    assert calls == []
    expected = vertices[index[-1]] @ turn[:, :3].T + turn[:, 3]
    np.testing.assert_allclose(moved[index[-1]], expected, atol=1e-12)


def test_another_callers_cvxopt_options_are_neither_used_nor_lost():
    """cvxopt.cholmod.options is one module-wide dict: an add-on asking for the
    simplicial mode there must not change this backend, nor be undone by it."""
    from cvxopt import cholmod

    matrix, vertices = spd_system()
    saved = cholmod.options
    theirs = {"supernodal": 0, "nmethods": 1}
    cholmod.options = theirs
    try:
        solution = factorize(matrix, "supernodal").solve(vertices)
        assert cholmod.options is theirs and theirs == {"supernodal": 0, "nmethods": 1}
    finally:
        cholmod.options = saved
    # nmethods=1 without a permutation would have failed the symbolic step.
    assert abs(matrix @ solution - vertices).max() <= 1e-9 * abs(vertices).max()


def test_fallback_to_cholmod_without_cvxopt(cvxopt_hidden):
    assert resolve_backend("auto", "few") == resolve_backend("auto", "many") == "cholmod"
    vertices, faces, index = tube(rings=12, segments=8)
    groups = np.zeros(len(index[-1]), dtype=np.int64)
    deformer = LaplacianDeformer(
        vertices, faces, index[0], index[-1], method="naive", affine_groups=groups
    )
    assert deformer.stats.backend == "cholmod"
    moved = deformer.deform(vertices[index[-1]] + [0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved[index[-1]], vertices[index[-1]] + [0.0, 0.0, 1.0])


def test_asking_for_supernodal_without_cvxopt_is_a_clear_error(cvxopt_hidden):
    with pytest.raises(ValueError, match="cvxopt"):
        resolve_backend("supernodal")


def test_fallback_to_superlu_without_either(monkeypatch):
    hide(monkeypatch, "cholespy", "cvxopt")
    assert resolve_backend("auto", "few") == resolve_backend("auto", "many") == "superlu"
    vertices, faces, index = tube(rings=12, segments=8)
    deformer = LaplacianDeformer(vertices, faces, index[0], index[-1], method="naive")
    assert deformer.stats.backend == "superlu"
    moved = deformer.deform(vertices[index[-1]] + [0.0, 0.0, 1.0])
    np.testing.assert_allclose(moved[index[-1]], vertices[index[-1]] + [0.0, 0.0, 1.0])


def test_asking_for_cholmod_without_cholespy_is_a_clear_error(cholespy_hidden):
    with pytest.raises(ValueError, match="cholespy"):
        resolve_backend("cholmod")


def test_unknown_backend():
    with pytest.raises(ValueError, match="unknown backend 'mkl'"):
        resolve_backend("mkl")


def nearly_singular_system():
    """A mesh Laplacian held by a 1e-14 diagonal: SPD in exact arithmetic only."""
    vertices, faces = icosphere(2)
    laplacian = cotangent_laplacian(vertices, faces)
    return (laplacian + sp.identity(len(vertices)) * 1e-14).tocsr()


@pytest.mark.parametrize("backend", CONCRETE)
def test_a_system_singular_to_working_precision_is_one_error_from_every_backend(backend, capfd):
    # SuperLU factored it and solved to garbage; CHOLMOD refused but printed its
    # warning on stdout, where the CLI writes its output.
    matrix = nearly_singular_system()
    coupling = sp.csr_matrix((matrix.shape[0], 1))
    with pytest.raises(ValueError, match=r"singular to working precision|not positive definite"):
        ReducedSystem(sp.tril(matrix, format="csr"), coupling, backend)
    assert capfd.readouterr().out == ""


@pytest.mark.parametrize("backend", CONCRETE)
def test_the_probe_passes_well_conditioned_systems(backend):
    matrix, vertices = spd_system()
    coupling = sp.csr_matrix((matrix.shape[0], 1))
    system = ReducedSystem(sp.tril(matrix, format="csr"), coupling, backend)
    assert abs(matrix @ system.factorization.solve(vertices) - vertices).max() <= 1e-9
