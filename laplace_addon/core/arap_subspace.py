"""ARAP reduced onto a skinning subspace with rotation clusters, for a drag's frames.

After Jacobson, Baran, Kavan, Popović and Sorkine, "Fast Automatic Skinning
Transformations" (SIGGRAPH 2012), with the handles exact and the model
consistent with wherever the drag starts. The unknowns move as

    x_u = b_u + Ũ q,        Ũ_i,(c,k) = w_c(i) x̂_ci,k,   x̂_ci = ((p_i − p_c)/ρ, 1)

the base b (the shape the drag started from, plus the harmonic response of
the ARAP Laplacian to the handles' affine motion since, which keeps every
handle exactly on its target) displaced by m affine maps q_c (4 × 3 each)
blended with smooth, local weights w_c: a partition of unity over the
unknowns, so that any affine map of a region is in the span. Each of
``cluster_count`` clusters of cells shares one rotation R_k:

    E_c(q, R) = Σ_k Σ_{i ∈ k} Σ_j w_ij ‖(x_i − x_j) − R_k (p_i − p_j)‖²
              = Σ_a x_aᵀ L₂ x_a + const − 2 Σ_k tr(R_kᵀ S_k),   S_k = K_k q + s_k

with L₂ the deformed-length Laplacian (arap_energy.py) and S_k the cluster's
covariance, linear in q through a sparse (3·clusters, 4m) matrix K formed at
bind. A local step is one Newton step per cluster toward its closest rotation,
from the last (rotations.py), a global step a product with the inverse of the
dense 4m × 4m Gram matrix Ũᵀ L₂ Ũ; a frame accelerates them with L-BFGS, whose
pairs it keeps over the drag. An iteration costs two products with K, nothing
of the mesh's size.

Consistency (a full-approximation correction, as in multigrid): the clusters
make E_c stiffer than the full energy E, so the model alone would pull a
converged shape off its minimum the moment a drag begins. At the start, the
linear term τ·q with τ = ∇_q E_c(0) − Ũᵀ∇E(b) is subtracted, so that the model's
gradient there is the full one's along the subspace: a converged start stays
put, an unconverged one keeps descending the full energy in the subspace's
directions, and what the model adds is its response to the handles' motion.

Weights: m controls by farthest-point sampling over the unknowns; w_c is
Wendland's C² kernel (1 − t)⁴(4t + 1) of the graph (edge-length) distance to
control c over a radius of ``_SUPPORT`` times the sampling's spacing, the
kernels normalized to sum to one at every unknown. Clusters: the Voronoi cells,
in graph distance, of ``cluster_count`` farthest points.

Inputs (``ArapSubspace``): the rest positions (n, 3), the roles, the bind's
``ArapTerms``, its factored ``ReducedSystem`` of the Laplacian (u, u) and the
handle groups (h,) whose affine motions the base follows exactly; ``solve``
takes the (h, 3) targets and returns the (u, 3) displacement and the clusters'
(9, clusters) rotations, which ``cell_rotations`` spreads over the cells.
"""

import functools
import os
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from .affine import motion_basis
from .inner import inner
from .lbfgs import ARMIJO, SHORTEST_STEP, Lbfgs
from .rotations import closest_rotation_components
from .scatter import scatter_sum

CONTROLS = 128
CLUSTERS = 512
# A control's kernel reaches this many times the sampling's spacing (the
# largest distance from a sample to its nearest control): every unknown is
# then covered by one to a few controls, and neighbours overlap smoothly.
_SUPPORT = 2.5
# Farthest points are drawn from at most this many of the unknowns: the spacing
# it leaves is that of the mesh's extent, not of its resolution.
_CANDIDATES = 8_000
# Kernels below this share of a vertex's largest are dropped (a sparser Ũ).
_NEGLIGIBLE = 1e-3
# The blend runs in single precision while its expected rounding is below this
# share of the rest shape's diagonal.
_SINGLE_ROUNDING = 1e-5
# The blend's rows per block, so that its (rows, 12) products stay in cache, and
# the blocks from which a worker thread takes half of them: below, a frame's
# blend lasts a few ms and waking the worker costs what it saves (``_blend``).
_BLEND_ROWS = 32_768
_THREADED_BLOCKS = 6
# A drag's L-BFGS keeps this many pairs.
_MEMORY = 8
# The bind's independent sparse products run on at most this many threads.
_THREADS = 2
# Eigenvalues of the Gram matrix below this share of its largest are its null space.
_NULL = 1e-12
# A handle motion farther than this from its groups' affine maps (in the solvers'
# frame, whose diagonal is 1 to √3, or relative to a larger motion) gets its
# harmonic response solved instead of fitted.
_AFFINE_RESIDUAL = 1e-12


def farthest_points(points, count):
    """Indices of `count` farthest points of `points` (k, 3), the first the most central.

    Also returns the spacings, (count,): entry j is the largest distance from a
    point to its nearest of the first j + 1 chosen.
    """
    count = min(count, len(points))
    chosen = np.empty(count, dtype=np.int64)
    spacings = np.empty(count)
    chosen[0] = np.argmin(((points - points.mean(axis=0)) ** 2).sum(axis=1))
    nearest = ((points - points[chosen[0]]) ** 2).sum(axis=1)
    # Per coordinate, in place: the loop runs `count` times over every point, and
    # an (k, 3) temporary reduced along its rows costs it 8× the time.
    coordinates = [np.ascontiguousarray(points[:, axis]) for axis in range(3)]
    squared, difference = np.empty_like(nearest), np.empty_like(nearest)
    for index in range(1, count):
        chosen[index] = farthest = int(np.argmax(nearest))
        spacings[index - 1] = nearest[farthest]
        squared.fill(0.0)
        for coordinate in coordinates:
            np.subtract(coordinate, coordinate[farthest], out=difference)
            difference *= difference
            squared += difference
        np.minimum(nearest, squared, out=nearest)
    spacings[count - 1] = nearest.max()
    return chosen, np.sqrt(spacings)


def edge_length_graph(rest, edges):
    lengths = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    count = len(rest)
    graph = sp.coo_matrix((lengths, (edges[:, 0], edges[:, 1])), shape=(count, count))
    return (graph + graph.T).tocsr()


def kernel_weights(graph, controls, radius, rows, chunk=16):
    """(len(rows), m) CSR partition-of-unity weights: Wendland kernels of the graph distance.

    A row no kernel reaches takes its nearest control's (graph distance) whole.
    """
    vertex_count = graph.shape[0]
    row_of = np.full(vertex_count, -1, dtype=np.int64)
    row_of[rows] = np.arange(len(rows))
    outside = np.setdiff1d(np.arange(vertex_count), rows)
    entries_rows, entries_values, column_counts = [], [], []
    for first in range(0, len(controls), chunk):
        block = controls[first : first + chunk]
        distances = dijkstra(graph, indices=block, limit=radius)
        distances[:, outside] = np.inf
        # Flat indices ascend by control, then by vertex: the entries come out in
        # CSC order, with no sort.
        flat = np.flatnonzero(np.isfinite(distances))
        local, vertex = np.divmod(flat, vertex_count)
        t = distances.ravel()[flat] / radius
        entries_rows.append(row_of[vertex])
        # (1 − t)⁴(4t + 1) by products: a float power takes 5× as long.
        kernel = 1.0 - t
        kernel *= kernel
        kernel *= kernel
        kernel *= 4.0 * t + 1.0
        entries_values.append(kernel)
        column_counts.append(np.bincount(local, minlength=len(block)))
    shape = (len(rows), len(controls))
    kernels = sp.csc_matrix(
        (
            np.concatenate(entries_values),
            np.concatenate(entries_rows),
            np.concatenate([[0], np.cumsum(np.concatenate(column_counts))]),
        ),
        shape=shape,
    ).tocsr()
    largest = _row_maxima(kernels)
    uncovered = np.flatnonzero(largest == 0)
    if len(uncovered):
        _, _, sources = dijkstra(graph, indices=controls, min_only=True, return_predecessors=True)
        source_control = np.full(graph.shape[0], -1, dtype=np.int64)
        source_control[controls] = np.arange(len(controls))
        reached = sources[rows[uncovered]] >= 0
        patch = sp.csr_matrix(
            (
                np.ones(reached.sum()),
                (uncovered[reached], source_control[sources[rows[uncovered[reached]]]]),
            ),
            shape=shape,
        )
        kernels = (kernels + patch).tocsr()
        kernels.sort_indices()
        largest = _row_maxima(kernels)
    entry_rows = np.repeat(np.arange(shape[0]), np.diff(kernels.indptr))
    keep = kernels.data >= _NEGLIGIBLE * largest[entry_rows]
    entry_rows, values = entry_rows[keep], kernels.data[keep]
    totals = np.bincount(entry_rows, weights=values, minlength=shape[0])
    totals[totals == 0] = 1.0
    indptr = np.concatenate([[0], np.cumsum(np.bincount(entry_rows, minlength=shape[0]))])
    return sp.csr_matrix((values / totals[entry_rows], kernels.indices[keep], indptr), shape=shape)


def _row_maxima(matrix):
    """Each row's largest stored entry of a CSR `matrix`, (rows,); 0 for an empty row."""
    filled = np.diff(matrix.indptr) > 0
    maxima = np.zeros(matrix.shape[0])
    maxima[filled] = np.maximum.reduceat(matrix.data, matrix.indptr[:-1][filled])
    return maxima


def cluster_labels(graph, seeds, vertices):
    """The nearest seed (graph distance) of each of `vertices`; unreached ones by component."""
    _, _, sources = dijkstra(graph, indices=seeds, min_only=True, return_predecessors=True)
    seed_of = np.full(graph.shape[0], -1, dtype=np.int64)
    seed_of[seeds] = np.arange(len(seeds))
    labels = seed_of[np.maximum(sources[vertices], 0)]
    unreached = sources[vertices] < 0
    if unreached.any():
        _, components = connected_components(graph, directed=False)
        _, extra = np.unique(components[vertices[unreached]], return_inverse=True)
        labels[unreached] = len(seeds) + extra
    _, labels = np.unique(labels, return_inverse=True)
    return labels


class ArapSubspace:
    """The reduced model of a bind (module docstring); ``solve`` runs a drag's frames."""

    def __init__(
        self,
        rest,
        edges,
        unknown,
        handles,
        terms,
        system,
        groups,
        group_count,
        controls=CONTROLS,
        clusters=CLUSTERS,
    ):
        self.rest, self.unknown, self.handles = rest, unknown, handles
        self.terms, self.system = terms, system
        self.groups, self.group_count = groups, group_count
        vertex_count = len(rest)
        graph = edge_length_graph(rest, edges)

        # Controls: farthest points of (a sample of) the unknowns; clusters: of the
        # active cells' vertices, which every cluster's rotation serves.
        rng = np.random.default_rng(0)  # the same model at every bind
        candidates = _sample(unknown, rng)
        order, spacings = farthest_points(rest[candidates], controls)
        control_vertices = candidates[order]
        self.control_count = len(control_vertices)
        spacing = max(float(spacings[-1]), 1e-12)
        weights = kernel_weights(graph, control_vertices, _SUPPORT * spacing, unknown)
        self._unknown_rest = rest[unknown]
        self._blend_points = np.hstack([self._unknown_rest / spacing, np.ones((len(unknown), 1))])
        self._control_points = rest[control_vertices] / spacing
        # W by rows, in blocks of _BLEND_ROWS (``_blend``), in double and in single
        # precision (where its rounding allows: it reads half the memory, which
        # is what bounds it); the two share W's indices.
        self._blend_blocks = _row_blocks(weights, _BLEND_ROWS)
        self._blend_points_single = self._blend_points.astype(np.float32)
        # The single blend's expected rounding (``_blend``): √(terms a row sums) ε₃₂
        # over the rest shape's diagonal, and the largest ‖p/ρ‖₁ a linear part meets.
        terms_per_row = 4 * max(int(np.diff(weights.indptr).max(initial=1)), 1)
        self._single_rounding = (
            np.sqrt(terms_per_row)
            * np.finfo(np.float32).eps
            / max(float(np.linalg.norm(np.ptp(rest, axis=0))), 1e-300)
        )
        self._point_extent = float(np.abs(self._blend_points[:, :3]).sum(axis=1).max(initial=0.0))
        # Ũ itself is never formed (``_times_basis``, ``_basis_transpose_times``):
        # W on the mesh's rows, and every vertex's (p/ρ, 1) to scale it by.
        row_counts = np.zeros(vertex_count, dtype=np.int64)
        row_counts[unknown] = np.diff(weights.indptr)
        weights = sp.csr_matrix(
            (weights.data, weights.indices, np.concatenate([[0], np.cumsum(row_counts)])),
            shape=(vertex_count, self.control_count),
        )
        self._weights_t = weights.T.tocsr()
        self._points = np.hstack([rest / spacing, np.ones((vertex_count, 1))])

        active = terms.active
        seeds = _sample(active, rng)
        seeds = seeds[farthest_points(rest[seeds], clusters)[0]]
        labels = cluster_labels(graph, seeds, active)
        self.cell_clusters = labels
        self.cluster_count = int(labels.max()) + 1
        cells = len(active)
        pooling = sp.csr_matrix(
            (np.ones(cells), (labels, np.arange(cells))), shape=(self.cluster_count, cells)
        )
        # G: the cells' covariance operator summed per cluster (component-major rows).
        self.covariance_operator = (
            sp.kron(sp.identity(3), pooling, format="csr") @ terms.covariance_operator
        ).tocsr()
        # K: a cluster's covariance depends on the few controls reaching its cells,
        # so K is sparse (8.5% filled at 100k with the defaults). Kept as
        # blockdiag(K, K, K) and its transpose, for products with the three
        # columns at once as one vector (``_columnwise``): scipy's product with a
        # single vector takes 0.6 of the time its product with three columns does.
        covariance_basis = sp.csr_matrix(self._times_basis(self.covariance_operator))
        self._covariance_columns = sp.kron(sp.identity(3), covariance_basis, format="csr")
        self._covariance_columns_t = sp.kron(sp.identity(3), covariance_basis.T, format="csr")

        # The handles' affine motions and their harmonic responses on the unknowns.
        handle_rest = rest[handles]
        self.motion_basis = motion_basis(handle_rest, groups, group_count, 1)
        self.responses = np.asarray(system.solve(self.motion_basis.toarray()))
        # The motions' fields on the mesh's rows: the responses, and the basis on the handles.
        motion_full = np.zeros((vertex_count, 4 * group_count))
        motion_full[unknown] = self.responses
        motion_full[handles] = self.motion_basis.toarray()
        self.covariance_motion = self.covariance_operator @ motion_full
        lengths = terms.deformed_lengths
        lengths_motion = lengths @ motion_full
        self.gram = self._gram(lengths, weights)
        self.gram_motion = self._basis_transpose_times(lengths_motion)  # (4m, 4g)
        self.motion_gram = motion_full.T @ lengths_motion  # (4g, 4g)
        self._motion_full, self._lengths = motion_full, lengths
        # Γ⁺ by eigenvalues: a control over a flat or straight region has affine
        # columns that move nothing (Ũv = 0), along which every right-hand side vanishes.
        eigenvalues, eigenvectors = np.linalg.eigh(self.gram)
        kept = eigenvalues > _NULL * eigenvalues.max()
        self.gram_inverse = (eigenvectors[:, kept] / eigenvalues[kept]) @ eigenvectors[:, kept].T
        # Each group's affine fit of its handles' motion m, (XᵀX)⁺ Xᵀ m with X its handles'
        # rows x̃ = (p, 1): linear in m, kept as one sparse (4g, h) matrix whose row
        # 4g + k has group g's entries, so that a frame fits with one product.
        homogeneous = np.hstack([handle_rest, np.ones((len(handles), 1))])
        normal = scatter_sum(groups, homogeneous[:, :, None] * homogeneous[:, None, :], group_count)
        fit_rows = np.einsum("hkl,hl->hk", np.linalg.pinv(normal)[groups], homogeneous)
        self._fit = sp.csr_matrix(
            (
                fit_rows.ravel(),
                (
                    (4 * groups[:, None] + np.arange(4)).ravel(),
                    np.repeat(np.arange(len(groups)), 4),
                ),
            ),
            shape=(4 * group_count, len(groups)),
        )
        self.state = None

    # Products with Ũ, from W --------------------------------------------------
    #
    # Column 4c + k of Ũ is W_c (p_k − p_c,k)/ρ for k < 3 and W_c for k = 3, so
    # Ũ = [D_0 W, D_1 W, D_2 W, W] C with D_k the diagonal of the vertices' k-th
    # coordinate of x̃ = (p/ρ, 1) and C subtracting p_c,k/ρ times the fourth block:
    # four products with W, a quarter of Ũ's entries each, and no Ũ in memory.

    def _times_basis(self, operator):
        """A Ũ, (r, 4m) dense, for a sparse A (r, n): the blocks Wᵀ D_k Aᵀ, k = 0…3.

        With Wᵀ on the left the product walks the rows of D_k Aᵀ in order (W's
        rows ascend), from cache, where A D_k W reads W's rows at random: 1.5×
        faster on igea.
        """
        transposed = sp.csr_matrix(operator).T.tocsr()  # (n, r)
        rows = np.repeat(np.arange(transposed.shape[0], dtype=np.int32), np.diff(transposed.indptr))

        def block(k):
            scaled = sp.csr_matrix(
                (transposed.data * self._points[rows, k], transposed.indices, transposed.indptr),
                shape=transposed.shape,
            )
            return (self._weights_t @ scaled).toarray()  # (m, r)

        blocks = np.stack(_in_parallel(block, range(4)))
        blocks[:3] -= blocks[3] * self._control_points.T[:, :, None]
        return blocks.transpose(2, 1, 0).reshape(transposed.shape[1], 4 * self.control_count)

    def _basis_transpose_times(self, fields):
        """Ũᵀ y, (4m, a), for y (n, a) dense on the mesh's rows."""
        fields = np.asarray(fields)
        stacked = (self._points[:, :, None] * fields[:, None, :]).reshape(len(fields), -1)
        sums = (self._weights_t @ stacked).reshape(self.control_count, 4, -1)
        sums[:, :3] -= self._control_points[:, :, None] * sums[:, 3:]
        return sums.reshape(4 * self.control_count, -1)

    def _gram(self, lengths, weights):
        """Γ = Ũᵀ L₂ Ũ, (4m, 4m): the ten distinct blocks (D_k W)ᵀ L₂ (D_l W), then C."""
        points, count = self._points, self.control_count
        weight_rows = np.repeat(np.arange(weights.shape[0]), np.diff(weights.indptr))

        def blocks_left_of(right):
            scaled = sp.csr_matrix(
                (weights.data * points[weight_rows, right], weights.indices, weights.indptr),
                shape=weights.shape,
            )
            product = (lengths @ scaled).tocsr()
            del scaled
            product_rows = np.repeat(
                np.arange(product.shape[0], dtype=np.int32), np.diff(product.indptr)
            )
            column = []
            for left in range(right + 1):
                rows_scaled = sp.csr_matrix(
                    (product.data * points[product_rows, left], product.indices, product.indptr),
                    shape=product.shape,
                )
                column.append((self._weights_t @ rows_scaled).toarray())
            return column

        blocks = np.empty((4, 4, count, count))
        # The largest column first, so that two threads share the ten products evenly.
        order = (3, 2, 1, 0)
        for right, column in zip(order, _in_parallel(blocks_left_of, order), strict=True):
            for left, block in enumerate(column):
                blocks[left, right], blocks[right, left] = block, block.T
        control_points = self._control_points.T  # (3, m): p_c,k / ρ
        blocks[:, :3] -= blocks[:, 3:] * control_points[None, :, None, :]
        blocks[:3] -= blocks[3:] * control_points[:, None, :, None]
        return blocks.transpose(2, 0, 3, 1).reshape(4 * count, 4 * count)

    # A drag ----------------------------------------------------------------

    def start(self, targets, positions, rotations=None):
        """Begin a drag at `positions` (n, 3), the handles at `targets` (h, 3).

        `rotations` (9, cells) are the full local step's at `positions` when at
        hand (the last result's), else None (the rest shape's, the identity).
        """
        terms = self.terms
        if rotations is None:
            rotations = np.repeat(np.eye(3).reshape(9, 1), len(terms.active), axis=1)
        state = _Drag()
        state.targets = targets.copy()
        # The base's displacement: `offset` plus the harmonic responses to the
        # handle groups' affine motion since the start, `fitted` (4g, 3), which
        # the blend adds (``_follow``).
        state.offset = positions[self.unknown] - self._unknown_rest
        state.fitted = np.zeros((4 * self.group_count, 3))
        lengths_base = self._lengths @ positions
        state.covariances = self.covariance_operator @ positions
        state.linear = self._basis_transpose_times(lengths_base)
        state.motion_linear = self._motion_full.T @ lengths_base
        state.quadratic = float(np.einsum("na,na->", positions, lengths_base))
        cluster_rotations = closest_rotation_components(_components(state.covariances))
        loads = np.zeros_like(positions)
        loads[terms.load_rows] = terms.loads(rotations)
        # τ = ∇_q E_c(0) − Ũᵀ∇E(b); the 2 L₂ b terms of both gradients cancel.
        state.correction = 2.0 * (
            self._basis_transpose_times(loads)
            - _columnwise(self._covariance_columns_t, _rows(cluster_rotations))
        )
        state.coefficients = np.zeros((4 * self.control_count, 3))
        state.gram_coefficients = np.zeros_like(state.coefficients)  # Γ q
        # Kept over the drag's frames; Γ Γ⁺ v = v for the v in Γ's range it meets.
        # The array's own product, not a closure over self: no reference cycle
        # through the state would keep a dropped binding's model alive.
        state.lbfgs = Lbfgs(_MEMORY, self.gram_inverse.__matmul__, np.copy)
        state.rotations = cluster_rotations
        self.state = state
        return state

    def solve(self, targets, iterations, stall=1e-6):
        """The drag's next frame: (u, 3) displacement and the (9, clusters) rotations.

        Moves the base with the handles (``_follow``), then runs at most
        `iterations` L-BFGS iterations of the reduced energy from the last frame's
        coefficients (``_iterate``), stopping once one lowers it by less than
        `stall` of it. ``state.history`` holds the frame's reduced energies, the
        last at the returned coefficients and rotations.
        """
        state = self.state
        self._follow(targets)
        coefficients, rotations, history = self._iterate(state, iterations, stall)
        state.coefficients, state.rotations, state.history = coefficients, rotations, history
        return self._blend(coefficients, state.offset, state.fitted), rotations

    def _local_step(self, state, coefficients, gram_coefficients, rotations):
        """The rotations at `coefficients` q (one Newton step from `rotations`) and E(q, R)."""
        components = _components(
            state.covariances + _columnwise(self._covariance_columns, coefficients)
        )
        # One Newton step from the last rotations, as the full local step takes
        # (arap_energy.py): it never lowers tr(RᵀS), so the energy never
        # increases, and the fixed points are the exact local step's.
        rotations = closest_rotation_components(components, rotations, step_tolerance=np.inf)
        energy = (
            state.quadratic
            + self.terms.rest_term
            + inner(coefficients, 2.0 * state.linear + gram_coefficients - state.correction)
            - 2.0 * inner(rotations, components)
        )
        return rotations, float(energy)

    def _iterate(self, state, iterations, stall):
        """L-BFGS on the reduced energy with Γ as its initial Hessian: (q, R, energies).

        ½∇E(q) = Γq − b(R), b = Kᵀ R − ℓ + τ/2, so the first direction, Γ⁺ b − q,
        is the local/global step [Liu, Bouaziz and Kavan 2017], and the pairs of
        steps and gradient changes correct it for how the rotations turn. They
        are kept over the drag's frames: the handles move the energy's linear
        terms and covariances, its curvature little. The two loops give
        d = −(Γ⁺ v + Σ c_i s_i) for the first loop's v, so Γ d = −(v + Σ c_i Γ s_i)
        needs no product with Γ (every vector here lies in Γ's range), and Γ q,
        which the energy needs, follows the steps. Backtracking to Armijo's
        decrease (the local/global step needs none); the energy never increases.
        """
        coefficients, gram_coefficients = state.coefficients, state.gram_coefficients
        rotations, energy = self._local_step(
            state, coefficients, gram_coefficients, state.rotations
        )
        history = [energy]
        lbfgs = state.lbfgs
        previous = None
        for _ in range(iterations):
            gradient = gram_coefficients - (
                _columnwise(self._covariance_columns_t, _rows(rotations))
                - state.linear
                + 0.5 * state.correction
            )
            if previous is not None:
                step, gram_step, previous_gradient = previous
                lbfgs.update(step, gradient - previous_gradient, gram_step)
            direction, gram_direction = lbfgs.direction_and_image(gradient)
            slope = 2.0 * inner(gradient, direction)
            length = 1.0
            while True:
                candidate = coefficients + length * direction
                gram_candidate = gram_coefficients + length * gram_direction
                candidate_rotations, candidate_energy = self._local_step(
                    state, candidate, gram_candidate, rotations
                )
                sufficient = candidate_energy <= energy + ARMIJO * length * slope
                if sufficient or not lbfgs.pairs or length <= SHORTEST_STEP:
                    break
                length *= 0.5
            if candidate_energy > energy:
                break  # no descent left but rounding
            previous = (candidate - coefficients, gram_candidate - gram_coefficients, gradient)
            gain = energy - candidate_energy
            coefficients, gram_coefficients = candidate, gram_candidate
            rotations, energy = candidate_rotations, candidate_energy
            history.append(energy)
            if gain < stall * abs(energy):
                break
        state.gram_coefficients = gram_coefficients
        return coefficients, rotations, history

    def _blend(self, coefficients, offset, fitted=None):
        """`offset` + Ũ q, (u, 3) float64: (p/ρ, 1) times W [A_c; t_c − A_cᵀ p_c/ρ];
        plus the handles' harmonic responses to their groups' affine maps `fitted`
        (4g, 3), if given.

        Column 4c + k of Ũ is w_c x̂_c,k with x̂_c = ((p − p_c)/ρ, 1), so with A_c the
        first three rows of the control's 4 × 3 map q_c and t_c its last,
        Ũ q = Σ_c w_c ((p/ρ)ᵀ A_c + t_c − (p_c/ρ)ᵀ A_c): one product with W, which
        has a quarter of Ũ's entries. Each map is laid out transposed (3 × 4), so
        that the contraction with (p/ρ, 1) runs along contiguous rows of four.

        A block of W's rows at a time, so that each block's (rows, 12) products
        are contracted and summed while in cache; from _THREADED_BLOCKS blocks on
        a worker thread takes half of them (scipy's products and numpy's loops
        release the GIL). Measured in whole frames (tubes bent in a drag, 2
        shared cores, both kinds in one process, medians): at 1M vertices, where
        the (u, 12) products no longer fit in cache, 75 ms a frame in blocks and
        59 ms with the worker, against 236 ms for one whole-mesh product by
        columns (69 against 82 ms in two runs of their own); within the noise
        (±1 ms) at 50k and 100k, where the worker's wake cost 0.5–1 ms.
        The responses are added here rather than into `offset` at each move:
        a pass over the mesh fewer. In single precision (``_blends_single``)
        where its rounding allows: it reads half the memory, which is what
        bounds it.
        """
        maps = self._control_maps(coefficients)
        single = self._blends_single(maps)
        transposed = maps.transpose(0, 2, 1).reshape(-1, 12)
        points = self._blend_points
        if single:
            transposed, points = transposed.astype(np.float32), self._blend_points_single
        blended = np.empty_like(offset)
        # numpy's floating-point error handling is per thread: the worker takes
        # the caller's, so that an overflow raises there too (deformer.py).
        errors = np.geterr()

        def blend_blocks(blocks):
            with np.errstate(**errors):
                for rows, weights_double, weights_single in blocks:
                    weights = weights_single if single else weights_double
                    block = (weights @ transposed).reshape(-1, 3, 4)
                    moved = np.einsum("uk,uak->ua", points[rows], block)
                    np.add(offset[rows], moved, out=blended[rows])
                    if fitted is not None:
                        blended[rows] += self.responses[rows] @ fitted

        blocks = self._blend_blocks
        worker = _frame_worker() if len(blocks) >= _THREADED_BLOCKS else None
        if worker is None:
            blend_blocks(blocks)
        else:
            half = len(blocks) // 2
            other = worker.submit(blend_blocks, blocks[:half])
            try:
                blend_blocks(blocks[half:])
            finally:
                wait([other])  # an error here leaves no half still writing
            other.result()
        return blended

    def _control_maps(self, coefficients):
        """(m, 4, 3): each control's linear part A_c and its t_c − A_cᵀ p_c/ρ."""
        maps = coefficients.reshape(-1, 4, 3).copy()
        maps[:, 3] -= np.einsum("ck,cka->ca", self._control_points, maps[:, :3])
        return maps

    def _blends_single(self, maps):
        """Whether `maps` (``_control_maps``) blend in single precision, Blender's own.

        While the expected rounding stays below ``_SINGLE_ROUNDING`` of the diagonal:
        √(terms) ε₃₂ times the largest term (p/ρ)ᵀ A_c + t_c − (p_c/ρ)ᵀ A_c can
        reach, which on the tubes' drags estimates 1.4e-6 and measures 1.4e-7.
        Not when the maps are large and cancel, as in a basis with more controls
        than the unknowns can tell apart.
        """
        largest_term = self._point_extent * np.abs(maps[:, :3]).max(initial=0.0) + np.abs(
            maps[:, 3]
        ).max(initial=0.0)
        return bool(self._single_rounding * largest_term <= _SINGLE_ROUNDING)

    def cell_rotations(self, cluster_rotations):
        """The active cells' (9, cells) rotations: each its cluster's of (9, clusters)."""
        return cluster_rotations[:, self.cell_clusters]

    def _follow(self, targets):
        """Move the base with the handles: by their groups' affine motion, or solved."""
        state = self.state
        moved = targets - state.targets
        if not moved.any():
            return
        fitted = self._fit @ moved
        residual = moved - self.motion_basis @ fitted
        if np.abs(residual).max() <= _AFFINE_RESIDUAL * max(np.abs(moved).max(), 1.0):
            # The responses' field is the blend's to add (a pass over the mesh fewer).
            state.fitted += fitted
            state.covariances += self.covariance_motion @ fitted
            state.linear += self.gram_motion @ fitted
            state.quadratic += 2.0 * np.einsum("ka,ka->", fitted, state.motion_linear) + np.einsum(
                "ka,ka->", fitted, self.motion_gram @ fitted
            )
            state.motion_linear += self.motion_gram @ fitted
        else:
            field = np.zeros_like(self.rest)
            field[self.handles] = moved
            field[self.unknown] = self.system.solve(moved)
            lengths_field = self._lengths @ field
            base = self._positions(state)
            state.quadratic += 2.0 * np.einsum("na,na->", base, lengths_field) + np.einsum(
                "na,na->", field, lengths_field
            )
            state.offset += field[self.unknown]
            state.covariances += self.covariance_operator @ field
            state.linear += self._basis_transpose_times(lengths_field)
            state.motion_linear += self._motion_full.T @ lengths_field
        state.targets = targets.copy()

    def _positions(self, state):
        positions = self.rest.copy()
        positions[self.handles] = state.targets
        positions[self.unknown] = self._unknown_rest + state.offset + self.responses @ state.fitted
        return positions


def _in_parallel(function, arguments):
    """[function(a) for a in arguments], on up to _THREADS threads.

    For the bind's sparse products, which scipy runs without the GIL: two
    threads take 0.6 of the time of one on igea's Gram products. More would
    each hold copies of their operands at once. Not for a frame's products:
    a pool started per frame costs what it saves, and even the kept worker
    (``_frame_worker``) pays only where a frame's blend lasts tens of
    milliseconds (``_THREADED_BLOCKS``): a kernel may wake a thread for a
    short task on the waking one's core (the benchmark machine's does), and
    two threads then take as long as one.
    """
    arguments = list(arguments)
    threads = min(len(arguments), _THREADS, _usable_cores())
    if threads <= 1:
        return [function(argument) for argument in arguments]
    with ThreadPoolExecutor(max_workers=threads) as executor:
        return list(executor.map(function, arguments))


def _row_blocks(weights, rows_per_block):
    """[(rows, W_rows, W_rows in float32)] for blocks of `rows_per_block` rows of CSR `weights`."""
    blocks = []
    for first in range(0, max(weights.shape[0], 1), rows_per_block):
        rows = slice(first, min(first + rows_per_block, weights.shape[0]))
        double = weights[rows]
        single = sp.csr_matrix(
            (double.data.astype(np.float32), double.indices, double.indptr), shape=double.shape
        )
        blocks.append((rows, double, single))
    return blocks


@functools.cache
def _frame_worker():
    """One worker thread for a frame's blend, kept for the session; None on a single core.

    Started once: a thread started per frame costs what the split saves.
    """
    if _usable_cores() < 2:
        return None
    return ThreadPoolExecutor(max_workers=1, thread_name_prefix="laplace-blend")


def _usable_cores():
    """The cores this process may run on (its affinity mask where the OS has one)."""
    counted = getattr(os, "process_cpu_count", None)  # Python 3.13
    if counted is not None:
        return counted() or 1
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1


def _columnwise(block_diagonal, values):
    """blockdiag(A, A, A) times `values` (c, 3), column by column: (r, 3)."""
    return (block_diagonal @ values.T.ravel()).reshape(3, -1).T


def _sample(vertices, rng):
    """At most _CANDIDATES of `vertices`, sorted."""
    if len(vertices) <= _CANDIDATES:
        return vertices
    return np.sort(rng.choice(vertices, _CANDIDATES, replace=False))


class _Drag:
    """A drag's state: the base, its products, τ, and the last frame's q and R."""


def _components(covariances):
    """(3·clusters, 3) covariance columns as (9, clusters) component-major (row 3a + b: S_ab)."""
    return np.ascontiguousarray(covariances.T).reshape(9, -1)


def _rows(rotations):
    """(9, clusters) component-major rotations as (3·clusters, 3): column a is R's row a."""
    return np.ascontiguousarray(rotations.reshape(3, -1).T)
