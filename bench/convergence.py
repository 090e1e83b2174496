"""ARAP convergence: this project and libigl, iteration by iteration, on two problems.

Both on the Botsch–Sorkine models, constraints = fixed ∪ handle of the ``.sel``:

- ``rigid`` — every constraint moved by the same rigid motion, the rotation part
  of the model's ``.def`` (projected onto SO(3): the file keeps six digits). The
  ARAP energy is zero at exactly one shape, the rigidly moved mesh M·V, so an
  iterate's error is known without a reference solver:
  ``RMS_i ‖u_i − M·v_i‖ / bounding-box diagonal``.
- ``handle`` — the benchmark's own edit: the handle moved by the ``.def``, the
  fixed part at rest. No closed-form answer, so the measure is the ARAP
  (spokes) energy itself, evaluated here independently of both solvers
  (libigl's cotangent weights, exact SVD rotations), relative to the energy of
  the constraints' motion applied to nothing else (the first guess).

libigl: ``arap_solve`` with ``max_iter = 1`` called repeatedly from the rest
shape with the constraints moved, its plain fixed-count iteration. This
project: ``deform(targets, warm_start=False, interactive=True)`` with the
interactive solve's fixed L-BFGS count set to each k measured (a fresh run per k, so whatever the
engine does across iterations — first guess, acceleration — is in use). The
answer is the smallest measured k at or below libigl's value after 100.
"""

import igl
import numpy as np
import scipy.sparse as sp

from laplace_addon.core import LaplacianDeformer
from laplace_addon.core.methods import arap as arap_method
from laplace_addon.io import transforms
from laplace_addon.io.selection_files import read_def, read_sel

from .libigl_arap import precomputation
from .meshes import SHARED_MESHES, read_off

MODELS = ("bar", "cactus")
QUICK_MODELS = ("bar",)
PROBLEMS = ("rigid", "handle")
REFERENCE_ITERATIONS = 100


def nearest_rotation(matrix):
    """The 4×4 `matrix` with its 3×3 part replaced by the closest rotation."""
    u, _, vt = np.linalg.svd(matrix[:3, :3])
    rigid = matrix.copy()
    rigid[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return rigid


def model(name, folder=SHARED_MESHES):
    """(vertices, triangles, status, motion) of botsch08_<name>, or None when absent.

    status is the .sel's per-vertex 0 fixed / 1 free / 2 handle; motion the rigid .def.
    """
    stem = folder / f"botsch08_{name}"
    if not all(stem.with_suffix(s).exists() for s in (".off", ".sel", ".def")):
        return None
    vertices, triangles = read_off(stem.with_suffix(".off"))
    selection = read_sel(stem.with_suffix(".sel"), len(vertices))
    status = np.ones(len(vertices), dtype=np.int64)
    status[selection.anchors] = 0
    status[selection.handle] = 2
    motion = nearest_rotation(read_def(stem.with_suffix(".def")))
    return vertices, triangles, status, motion


def error(positions, answer, diagonal):
    """RMS distance of `positions` from `answer`, relative to `diagonal`."""
    return float(np.sqrt(((positions - answer) ** 2).sum(axis=1).mean()) / diagonal)


class SpokesEnergy:
    """E(U) = Σ_i min_{R_i ∈ SO(3)} Σ_j w_ij ‖(u_i − u_j) − R_i (v_i − v_j)‖².

    w_ij from ``igl.cotmatrix``, j over the neighbours of i (the spokes energy).
    """

    def __init__(self, vertices, triangles):
        cotangents = igl.cotmatrix(vertices, triangles).tocoo()
        off = cotangents.row != cotangents.col
        self.i, self.j = cotangents.row[off], cotangents.col[off]
        self.weights = cotangents.data[off]
        self.rest_edges = vertices[self.i] - vertices[self.j]
        # Row i sums the terms of the directed edges (i, j): a scatter as one sparse product.
        self.scatter = sp.csr_matrix(
            (np.ones(len(self.i)), (self.i, np.arange(len(self.i)))),
            shape=(len(vertices), len(self.i)),
        )

    def __call__(self, positions):
        edges = positions[self.i] - positions[self.j]
        weighted = self.weights[:, None] * self.rest_edges
        outer = (edges[:, :, None] * weighted[:, None, :]).reshape(-1, 9)
        covariances = (self.scatter @ outer).reshape(-1, 3, 3)
        # R_i = argmax tr(Rᵀ S_i), S_i = Σ_j w_ij e'_ij e_ijᵀ: U diag(1, 1, ±1) Vᵀ.
        u, _, vt = np.linalg.svd(covariances)
        u[np.linalg.det(u @ vt) < 0, :, 2] *= -1.0
        rotations = u @ vt
        residual = edges - np.einsum("eab,eb->ea", rotations[self.i], self.rest_edges)
        return float(self.weights @ (residual**2).sum(axis=1))


def project_counts(quick):
    """The iteration counts k at which this project's run is measured."""
    if quick:
        return [1, 2, 3, 5, 8, 10, 15, 25]
    return [*range(1, 31), *range(35, REFERENCE_ITERATIONS + 1, 5)]


def compare(name, problem, quick=False):
    """Both solvers' per-iteration measure on botsch08_<name>; None when the files are absent.

    `problem` is "rigid" (error from the known answer) or "handle" (energy).
    """
    loaded = model(name)
    if loaded is None:
        return None
    vertices, triangles, status, motion = loaded
    constrained = np.flatnonzero(status != 1)
    diagonal = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    if problem == "rigid":
        answer = transforms.apply_affine(motion, vertices)
        targets = answer[constrained]
        anchors, handles = np.empty(0, dtype=np.int64), constrained
        measure_name = "RMS distance from the rigidly moved mesh / bounding-box diagonal"

        def measure(positions):
            return error(positions, answer, diagonal)
    else:
        moved = status == 2
        targets = vertices[constrained].copy()
        targets[moved[constrained]] = transforms.apply_affine(motion, vertices[status == 2])
        anchors, handles = np.flatnonzero(status == 0), np.flatnonzero(status == 2)
        energy = SpokesEnergy(vertices, triangles)
        start = vertices.copy()
        start[constrained] = targets
        initial = energy(start)
        measure_name = "spokes ARAP energy / energy of the first guess (rest, constraints moved)"

        def measure(positions):
            return energy(positions) / initial

    data = precomputation(vertices, triangles, constrained.astype(np.int32), max_iter=1)
    current = vertices.copy()
    current[constrained] = targets
    libigl = []
    for _ in range(REFERENCE_ITERATIONS):
        current = igl.arap_solve(targets, data, current)
        libigl.append(measure(current))

    counts = project_counts(quick)
    project = []
    handle_targets = targets[np.searchsorted(constrained, handles)]
    budget = arap_method.INTERACTIVE_ITERATIONS
    try:
        for count in counts:
            # The fixed-count L-BFGS iteration is the interactive solve's; libigl's
            # energy, negative weights included, so that both minimize the same.
            arap_method.INTERACTIVE_ITERATIONS = count
            deformer = LaplacianDeformer(
                vertices, triangles, anchors, handles, method="arap", keep_negative_weights=True
            )
            project.append(
                measure(deformer.deform(handle_targets, warm_start=False, interactive=True))
            )
    finally:
        arap_method.INTERACTIVE_ITERATIONS = budget

    reference = libigl[-1]
    reached = [k for k, e in zip(counts, project, strict=True) if e <= reference]
    needed = reached[0] if reached else None
    return {
        "model": f"botsch08_{name}",
        "problem": problem,
        "vertices": len(vertices),
        "constraints": len(constrained),
        "rotation_degrees": float(
            np.degrees(np.arccos(np.clip((np.trace(motion[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
        ),
        "measure": measure_name,
        "libigl": libigl,
        "project_iterations": counts,
        "project": project,
        "libigl_reference": reference,
        "iterations_to_reference": needed,
        # Only measured counts are tried: the true count lies in (previous count, needed].
        "previous_measured_count": (
            counts[counts.index(needed) - 1] if needed and counts.index(needed) else 0
        ),
    }


def run(quick=False):
    """Each model present × problem, keyed "<model>-<problem>"; a reason when none is present.

    `quick` measures the bar only, at fewer iteration counts.
    """
    results = {
        f"{name}-{problem}": compare(name, problem, quick)
        for name in (QUICK_MODELS if quick else MODELS)
        for problem in PROBLEMS
    }
    present = {name: result for name, result in results.items() if result is not None}
    if not present:
        return {"skipped": f"botsch08_* meshes not found in {SHARED_MESHES}"}
    return present
