"""The reduced ARAP model for drags (core/arap_subspace.py, drag_model="subspace")."""

import numpy as np
import pytest
import scipy.sparse as sp

from laplace_addon.core import LaplacianDeformer, arap_subspace
from laplace_addon.core.arap_subspace import ArapSubspace, _columnwise
from laplace_addon.core.methods import arap
from tests.meshes import diagonal, tube, twisted_targets


def drag_poses(vertices, handles, steps=6, degrees=90.0, shift=(0.5, 0.0, -0.5)):
    """The handles' targets along a drag: turned and shifted a share more each step."""
    for step in range(1, steps + 1):
        share = step / steps
        yield twisted_targets(vertices, handles, share * degrees, share * np.asarray(shift))


def subspace_deformer(small_tube, **options):
    vertices, faces, anchors, handles = small_tube
    return LaplacianDeformer(
        vertices, faces, anchors, handles, method="arap", drag_model="subspace", **options
    )


def full_model(deformer):
    """Every unknown a control and every cell a cluster: the reduced model spans all of ARAP."""
    solver = deformer._solver
    problem = solver.problem
    return solver, ArapSubspace(
        problem.rest,
        problem.edges,
        problem.unknown,
        problem.handles,
        solver.terms,
        solver.system,
        solver.handle_groups,
        int(solver.handle_groups.max()) + 1,
        controls=len(problem.unknown),
        clusters=len(solver.terms.active),
    )


def formed_basis(model):
    """Ũ (n, 4m) entry by entry from its definition, which the model never forms."""
    weights = sp.vstack([double for _, double, _ in model._blend_blocks]).tocoo()  # (u, m)
    local = model._blend_points[weights.row, :3] - model._control_points[weights.col]
    values = np.hstack([local, np.ones((weights.nnz, 1))]) * weights.data[:, None]
    return sp.csr_matrix(
        (
            values.ravel(),
            (
                np.repeat(model.unknown[weights.row], 4),
                (4 * weights.col[:, None] + np.arange(4)).ravel(),
            ),
        ),
        shape=(len(model.rest), 4 * model.control_count),
    )


@pytest.mark.parametrize(
    "rows_per_block, cores", [(arap_subspace._BLEND_ROWS, None), (97, None), (97, 1)]
)
def test_products_with_the_basis_are_those_of_the_basis_formed(rows_per_block, cores, monkeypatch):
    # 97 rows a block: the blend in many blocks, shared with the worker thread, or
    # all on the caller's where a single core leaves no worker.
    monkeypatch.setattr(arap_subspace, "_BLEND_ROWS", rows_per_block)
    if cores is not None:
        monkeypatch.setattr(arap_subspace, "_usable_cores", lambda: cores)
        worker = arap_subspace._frame_worker.__wrapped__()
        assert worker is None
        monkeypatch.setattr(arap_subspace, "_frame_worker", lambda: worker)
    vertices, faces, index = tube(rings=40, segments=24, height=5.0)
    deformer = LaplacianDeformer(
        vertices, faces, index[0], index[-1], method="arap", drag_model="subspace"
    )
    for targets in drag_poses(vertices, index[-1]):
        deformer.deform(targets, interactive=True)
    model = deformer._solver.subspace
    assert model.control_count == 128
    blocks = model._blend_blocks
    assert len(blocks) == -(-len(model.unknown) // rows_per_block)
    assert rows_per_block > len(model.unknown) or len(blocks) >= arap_subspace._THREADED_BLOCKS
    assert [rows.start for rows, _, _ in blocks[1:]] == [rows.stop for rows, _, _ in blocks[:-1]]
    basis = formed_basis(model)

    def assert_close(computed, expected, share=1e-12):
        assert np.abs(computed - expected).max() <= share * np.abs(expected).max()

    rng = np.random.default_rng(0)
    assert_close(model.gram, (basis.T @ model.terms.deformed_lengths @ basis).toarray())
    covariance_basis = model.covariance_operator @ basis
    coefficients = rng.standard_normal((4 * model.control_count, 3))
    assert_close(
        _columnwise(model._covariance_columns, coefficients), covariance_basis @ coefficients
    )
    rows = rng.standard_normal((3 * model.cluster_count, 3))
    assert_close(_columnwise(model._covariance_columns_t, rows), covariance_basis.T @ rows)
    fields = rng.standard_normal((len(model.rest), 3))
    assert_close(model._basis_transpose_times(fields), basis.T @ fields)
    # A drag's maps blend in single precision, within 1e-6 of the diagonal; maps
    # large enough to lose that blend in double.
    coefficients = model.state.coefficients
    offset = rng.standard_normal((len(model.unknown), 3))
    assert model._blends_single(model._control_maps(coefficients))
    blended = model._blend(coefficients, offset)
    assert blended.dtype == np.float64
    extent = np.linalg.norm(np.ptp(model.rest, axis=0))
    exact = (basis @ coefficients)[model.unknown] + offset
    assert np.abs(blended - exact).max() <= 1e-6 * extent
    large = 1e6 * coefficients
    assert not model._blends_single(model._control_maps(large))
    assert_close(model._blend(large, offset), (basis @ large)[model.unknown] + offset)
    # An overflow raises under the caller's error state, in the worker's blocks too
    # (it takes the first half of them): the deformer turns it into a clear error.
    translations = np.zeros_like(coefficients)
    translations[3::4] = 1e308
    huge = np.zeros_like(offset)
    huge[: len(huge) // 4] = 1.7e308
    with np.errstate(over="raise"), pytest.raises(FloatingPointError):
        model._blend(translations, huge)


def test_lbfgs_follows_the_gram_product_through_its_steps():
    # Γq is carried through the steps, Γd from the pairs' Γs, with no product with Γ.
    vertices, faces, index = tube(rings=40, segments=24, height=5.0)
    deformer = LaplacianDeformer(
        vertices, faces, index[0], index[-1], method="arap", drag_model="subspace"
    )
    for targets in drag_poses(vertices, index[-1], steps=12):
        deformer.deform(targets, interactive=True)
    model = deformer._solver.subspace
    assert len(model.state.lbfgs.pairs) >= 2
    product = model.gram @ model.state.coefficients
    assert np.abs(model.state.gram_coefficients - product).max() <= 1e-9 * np.abs(product).max()


def test_every_vertex_a_control_is_full_arap(small_tube):
    vertices, _, _, handles = small_tube
    deformer = subspace_deformer(small_tube, tolerance=1e-9, max_iterations=500)
    solver, model = full_model(deformer)
    assert model.control_count == len(solver.problem.unknown)
    assert model.cluster_count == len(solver.terms.active)
    targets = twisted_targets(vertices, handles, degrees=60)
    local = (targets - deformer._origin) / deformer._unit
    problem = solver.problem
    model.start(problem.rest[problem.handles], problem.rest.copy())
    displacement, cluster_rotations = model.solve(local, 3)
    rotations = model.cell_rotations(cluster_rotations)
    # From rest τ = 0 and each cell its own cluster: the reduced energy is E itself,
    # to the rounding of a Gram matrix with a null space (four columns a vertex)
    # whose blocks cancel by (extent / edge length)² (``ArapSubspace._gram``).
    positions = solver._positions(local, displacement)
    energy = solver.terms.energy(positions, solver.terms.loads(rotations))
    assert model.state.history[-1] == pytest.approx(energy, rel=1e-8)
    # Its local/global iterations are ARAP's: they reach the full minimum.
    for _ in range(40):
        displacement, _ = model.solve(local, 50)
    converged = deformer.deform(targets)
    reduced = deformer.rest.copy()
    reduced[deformer.unknown] += deformer._unit * displacement
    reduced[deformer.handles] = targets
    assert np.abs(reduced - converged).max() < 1e-4 * diagonal(vertices)


def test_the_reduced_energy_never_increases(small_tube):
    vertices, _, _, handles = small_tube
    deformer = subspace_deformer(small_tube)
    for targets in drag_poses(vertices, handles):
        deformer.deform(targets, interactive=True)
        history = np.asarray(deformer.stats.energy_history)
        assert len(history) >= 2
        assert np.all(np.diff(history) <= 1e-12 * np.abs(history).max())
        assert deformer.stats.result == "interactive"


def test_constraints_are_exact_and_the_shape_bends(small_tube):
    vertices, _faces, anchors, handles = small_tube
    deformer = subspace_deformer(small_tube)
    for targets in drag_poses(vertices, handles):
        positions = deformer.deform(targets, interactive=True)
    assert np.abs(positions[handles] - targets).max() < 1e-12
    assert np.array_equal(positions[anchors], vertices[anchors])
    # Better than the handles' harmonic response alone (the naive shape's ARAP energy).
    solver = deformer._solver
    local = (targets - deformer._origin) / deformer._unit
    reduced_energy = solver._local_step(local, *solver.previous, 1e-12)[1]
    harmonic = solver.system.solve(local - solver.problem.rest[handles])
    harmonic_energy = solver._local_step(local, harmonic, None, 1e-12)[1]
    assert reduced_energy < 0.8 * harmonic_energy
    assert deformer.stats.subspace_controls > 0 and deformer.stats.subspace_clusters > 0


def test_a_drag_from_a_converged_shape_starts_where_it_is(small_tube):
    vertices, _, _, handles = small_tube
    deformer = subspace_deformer(small_tube)
    targets = twisted_targets(vertices, handles, degrees=60)
    converged = deformer.deform(targets)
    still = deformer.deform(targets, interactive=True)
    assert np.abs(still - converged).max() < 1e-6 * diagonal(vertices)
    # A move continues from it, and a move back returns near it.
    deformer.deform(twisted_targets(vertices, handles, degrees=70), interactive=True)
    back = deformer.deform(targets, interactive=True)
    assert np.abs(back - converged).max() < 1e-2 * diagonal(vertices)


def test_a_drags_running_terms_are_those_of_its_base(small_tube):
    # A drag keeps its base's terms by increments: an affine move through the groups'
    # fitted maps (whose responses the blend adds), any other by a solved field. After
    # a mix of both they are the terms of the base recomputed.
    vertices, _, _, handles = small_tube
    deformer = subspace_deformer(small_tube)
    poses = list(drag_poses(vertices, handles, steps=4))
    pulled = poses[2].copy()
    pulled[0] += [0.2, -0.1, 0.3]
    for targets in (poses[0], poses[1], pulled, poses[3]):
        deformer.deform(targets, interactive=True)
    model = deformer._solver.subspace
    state = model.state
    assert np.abs(state.fitted).max() > 0  # the affine moves went through the fitted maps
    base = model._positions(state)
    lengths = model._lengths @ base

    def assert_close(kept, recomputed):
        assert np.abs(kept - recomputed).max() <= 1e-10 * np.abs(recomputed).max()

    assert_close(np.array(state.quadratic), np.einsum("na,na->", base, lengths))
    assert_close(state.covariances, model.covariance_operator @ base)
    assert_close(state.linear, model._basis_transpose_times(lengths))
    assert_close(state.motion_linear, model._motion_full.T @ lengths)
    no_maps = np.zeros_like(state.coefficients)
    blended = model._blend(no_maps, state.offset, state.fitted) + model._unknown_rest
    assert_close(blended, base[model.unknown])


def test_non_affine_targets_are_still_met_exactly(small_tube):
    vertices, _, _, handles = small_tube
    deformer = subspace_deformer(small_tube)
    targets = twisted_targets(vertices, handles, degrees=30)
    targets[0] += [0.2, -0.1, 0.3]  # one handle vertex pulled off its ring's rigid motion
    positions = deformer.deform(targets, interactive=True)
    assert np.abs(positions[handles] - targets).max() < 1e-12
    history = np.asarray(deformer.stats.energy_history)
    assert np.all(np.diff(history) <= 1e-12 * np.abs(history).max())


def test_refinement_after_a_reduced_drag_is_the_cold_converged_shape(small_tube):
    vertices, _, _, handles = small_tube
    deformer = subspace_deformer(small_tube, tolerance=1e-7)
    for targets in drag_poses(vertices, handles):
        dragged = deformer.deform(targets, interactive=True)
    solver = deformer._solver
    local = (targets - deformer._origin) / deformer._unit
    dragged_energy = solver._local_step(local, *solver.previous, 1e-12)[1]
    refinement = deformer.refinement()
    previews = []
    while not refinement.step():
        preview = refinement.take_preview()
        if preview is not None:
            previews.append(preview)
    assert deformer.stats.result == "refined"
    # Started cold, as a frame change solves: the same shape, whatever the drag did.
    cold = LaplacianDeformer(*small_tube, method="arap", tolerance=1e-7)
    expected = cold.deform(targets, warm_start=False)
    assert np.abs(refinement.positions - expected).max() < 1e-12 * diagonal(vertices)
    # No preview shows a shape of higher energy than the drag's.
    assert previews
    for preview in previews:
        displacement = (
            preview[deformer.unknown] - deformer.rest[deformer.unknown]
        ) / deformer._unit
        energy = solver._local_step(local, displacement, None, 1e-12)[1]
        assert energy < dragged_energy
    assert np.abs(dragged - expected).max() > np.abs(previews[-1] - expected).max()


def test_affine_groups_drive_the_model(small_tube):
    vertices, _faces, _anchors, handles = small_tube
    deformer = subspace_deformer(small_tube, affine_groups=np.zeros(len(handles), dtype=int))
    turn = np.eye(4)
    turn[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    positions = deformer.deform_affine(turn[None], interactive=True)
    assert deformer.stats.result == "interactive"
    assert np.abs(positions[handles] - vertices[handles] @ turn[:3, :3].T).max() < 1e-12


def test_soft_constraints_keep_the_iterations(small_tube):
    deformer = subspace_deformer(small_tube, constraints="soft")
    assert deformer.stats.subspace_controls == 0
    assert not deformer.options.relevant().get("drag_model")


def test_the_model_is_the_same_at_every_bind():
    vertices, faces, index = tube(rings=60, segments=20, height=12.0)
    first, second = (
        LaplacianDeformer(vertices, faces, index[0], index[-1], drag_model="subspace")
        for _ in range(2)
    )
    targets = twisted_targets(vertices, index[-1], degrees=45)
    assert np.array_equal(
        first.deform(targets, interactive=True), second.deform(targets, interactive=True)
    )


def test_unknown_drag_model_is_refused(small_tube):
    with pytest.raises(ValueError, match="drag_model"):
        LaplacianDeformer(*small_tube, method="arap", drag_model="fast")


def test_auto_takes_the_reduced_model_from_its_size():
    # 150 rings of 100: 14,800 unknowns below SUBSPACE_FROM, 15,000 at it (one ring more).
    for rings, expected in ((150, "iterations"), (152, "subspace")):
        vertices, faces, index = tube(rings=rings, segments=100, height=20.0)
        deformer = LaplacianDeformer(vertices, faces, index[0], index[-1])
        unknowns = len(deformer.unknown)
        assert (unknowns >= arap.SUBSPACE_FROM) == (expected == "subspace")
        assert deformer.options.drag_model == "auto"
        assert deformer.stats.drag_model == expected
        assert deformer.stats.subspace_controls == 0  # built on first need only
        deformer.prepare_drag()
        assert (deformer.stats.subspace_controls > 0) == (expected == "subspace")


def test_the_reduced_model_is_built_on_first_need(small_tube):
    vertices, _, _, handles = small_tube
    targets = twisted_targets(vertices, handles, degrees=60)
    lazy = subspace_deformer(small_tube)
    lazy.deform(targets)  # converged: no reduced model needed
    assert lazy._solver.subspace is None and lazy.stats.subspace_controls == 0
    lazy.deform(targets, interactive=True)  # the first drag builds it
    assert lazy.stats.result == "interactive" and lazy.stats.subspace_controls > 0
    # Bind's prepare_drag builds it ahead, once, and counts its time in the bind's.
    prepared = subspace_deformer(small_tube)
    before = prepared.stats.bind_seconds
    prepared.prepare_drag()
    model = prepared._solver.subspace
    assert model is not None and prepared.stats.bind_seconds > before
    prepared.prepare_drag()
    assert prepared._solver.subspace is model
    fresh = subspace_deformer(small_tube)
    assert np.array_equal(
        prepared.deform(targets, interactive=True), fresh.deform(targets, interactive=True)
    )


def test_auto_runs_what_it_names(small_tube, monkeypatch):
    vertices, _, _, handles = small_tube
    targets = twisted_targets(vertices, handles, degrees=60)
    for threshold, model in ((len(vertices), "iterations"), (1, "subspace")):
        monkeypatch.setattr(arap, "SUBSPACE_FROM", threshold)
        chosen = LaplacianDeformer(*small_tube, drag_model="auto")
        named = LaplacianDeformer(*small_tube, drag_model=model)
        assert chosen.stats.drag_model == named.stats.drag_model == model
        shape = chosen.deform(targets, interactive=True)
        assert chosen.stats.result == "interactive"
        assert np.array_equal(shape, named.deform(targets, interactive=True))
        # Without the flag both converge, whatever the drag model.
        np.testing.assert_allclose(
            chosen.deform(targets), named.deform(targets), atol=1e-4 * diagonal(vertices)
        )


def test_auto_keeps_the_iterations_with_soft_constraints_and_names_none_elsewhere(
    small_tube, monkeypatch
):
    monkeypatch.setattr(arap, "SUBSPACE_FROM", 1)
    soft = LaplacianDeformer(*small_tube, constraints="soft")
    assert soft.stats.drag_model == "iterations" and soft.stats.subspace_controls == 0
    for method in ("naive", "lse"):
        assert LaplacianDeformer(*small_tube, method=method).stats.drag_model == ""


def test_a_reduced_model_out_of_memory_leaves_drags_to_the_iterations(small_tube, monkeypatch):
    vertices, _, _, handles = small_tube
    targets = twisted_targets(vertices, handles, degrees=60)
    deformer = subspace_deformer(small_tube)

    def no_room(*_args, **_kwargs):
        raise MemoryError

    monkeypatch.setattr(arap, "ArapSubspace", no_room)
    with pytest.raises(MemoryError):
        deformer.deform(targets, interactive=True)
    assert deformer.stats.drag_model == "iterations"
    # The next frame runs the full iterations, with no second attempt at the model.
    shape = deformer.deform(targets, interactive=True)
    assert deformer.stats.result == "interactive"
    assert deformer.stats.iterations == arap.INTERACTIVE_ITERATIONS
    assert np.abs(shape[handles] - targets).max() < 1e-12
