"""Solver backends: agreement, the SuperLU fallback without cholespy, failures."""

import builtins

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


def spd_system():
    vertices, faces = icosphere(3)
    laplacian = cotangent_laplacian(vertices, faces)
    return (laplacian @ laplacian + sp.identity(len(vertices)) * 1e-3).tocsr(), vertices


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
def test_backend_solves_three_right_hand_sides(backend):
    matrix, vertices = spd_system()
    solution = factorize(matrix, backend).solve(vertices)
    assert solution.shape == vertices.shape
    assert abs(matrix @ solution - vertices).max() <= 1e-10 * abs(vertices).max()


def test_backends_agree():
    matrix, vertices = spd_system()
    cholmod = factorize(matrix, "cholmod").solve(vertices)
    superlu = factorize(matrix, "superlu").solve(vertices)
    assert abs(cholmod - superlu).max() <= 1e-8 * abs(cholmod).max()


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_deformations_agree_across_backends(method):
    vertices, faces, index = tube(rings=20, segments=12)
    targets = vertices[index[-1]] + [0.3, 0.2, 0.5]
    results = [
        LaplacianDeformer(
            vertices, faces, index[0], index[-1], method=method, backend=backend
        ).deform(targets)
        for backend in ("cholmod", "superlu")
    ]
    assert abs(results[0] - results[1]).max() <= 1e-8


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
def test_singular_matrix_is_a_value_error(backend):
    singular = sp.csr_matrix(np.diag([1.0, 2.0, 0.0, 3.0]))
    with pytest.raises(ValueError, match=r"positive definite|singular"):
        factorize(singular, backend)


def test_cholmod_rejects_an_indefinite_matrix():
    with pytest.raises(ValueError, match="not positive definite"):
        factorize(-sp.identity(4, format="csr"), "cholmod")


@pytest.fixture
def cholespy_hidden(monkeypatch):
    real_import = builtins.__import__

    def refuse_cholespy(name, *args, **kwargs):
        if name == "cholespy" or name.startswith("cholespy."):
            raise ImportError("cholespy hidden by the test")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", refuse_cholespy)
    assert not solvers.cholmod_available()


def test_auto_prefers_cholmod():
    assert resolve_backend("auto") == "cholmod"


def test_fallback_to_superlu_without_cholespy(cholespy_hidden):
    assert resolve_backend("auto") == "superlu"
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


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
def test_a_system_singular_to_working_precision_is_one_error_from_every_backend(backend, capfd):
    # SuperLU factored it and solved to garbage; CHOLMOD refused but printed its
    # warning on stdout, where the CLI writes its output.
    matrix = nearly_singular_system()
    coupling = sp.csr_matrix((matrix.shape[0], 1))
    with pytest.raises(ValueError, match=r"singular to working precision|not positive definite"):
        ReducedSystem(sp.tril(matrix, format="csr"), coupling, backend)
    assert capfd.readouterr().out == ""


@pytest.mark.parametrize("backend", ["cholmod", "superlu"])
def test_the_probe_passes_well_conditioned_systems(backend):
    matrix, vertices = spd_system()
    coupling = sp.csr_matrix((matrix.shape[0], 1))
    system = ReducedSystem(sp.tril(matrix, format="csr"), coupling, backend)
    assert abs(matrix @ system.factorization.solve(vertices) - vertices).max() <= 1e-9
