"""As-Rigid-As-Possible surface energy with cotangent spokes [Sorkine and Alexa 2007].

    E(V', R) = Σ_i Σ_{j ∈ N(i)} w_ij ‖(v'_i − v'_j) − R_i (v_i − v_j)‖²

This is libigl's ``ARAP_ENERGY_TYPE_SPOKES``.

Local step: R_i = argmax tr(R_iᵀ A_i) with A_i = Σ_j w_ij e'_ij e_ijᵀ
(rotations.py), warm-started from the previous rotations: one Newton step per
iteration (_LOCAL_STEP_TOLERANCE).
Global step: ∂E/∂v'_i = 0 gives L V' = b with the same positive semidefinite
cotangent Laplacian L as laplacian.py and

    b_i = Σ_j (w_ij / 2) (R_i + R_j)(v_i − v_j)                       [eq. 8–9]

so L is factored once and each iteration forms b and back-substitutes.

Everything per iteration is a sparse product with a matrix built at bind, so
no per-edge 3×3 temporaries are formed. With k_ij = w_ij e_ij and c_i = Σ_j k_ij:

    A_i = v'_i c_iᵀ − Σ_j v'_j k_ijᵀ,         b_i = ½ R_i c_i + ½ Σ_j R_j k_ij,
    E   = Σ_ij w_ij ‖e'_ij‖² + Σ_ij w_ij ‖e_ij‖² − 2 Σ_i tr(R_iᵀ A_i),

the last making the energy a by-product of the local step. The alignment is
also linear in V': Σ_i tr(R_iᵀ A_i) = Σ_x v'_x · q_x with q_x = 2 b_x at the
unknowns, so the energy of any V' for given R is a by-product of the load
(a warm start's first energy needs no local step). A and R are held
component-major, (9, cells) with row 3a + b holding entry (a, b) of every
cell, the layout the local step streams over (rotations.py): A's rows 3a…3a+2
are one sparse product with the column v'_a, q's column a one with R's rows
3a…3a+2, so neither is ever transposed or copied into (cells, 3, 3) form.

Negative cotangent weights (obtuse angles) make E indefinite in the edges:
E can fall below its rest value 0, the rest shape is then a saddle, and an
iteration started near it slides away to a distorted minimum. The deformer
therefore raises every negative weight to zero by default (E ≥ 0, the rest
shape its minimum). For comparisons with libigl, which keeps them, it can keep
them too (``keep_negative_weights``), except where they would make a cell's
rest covariance A_i = Σ_j w_ij e_ij e_ijᵀ indefinite: such a cell prefers a
turned rotation even at rest, so the rest shape would not even be a fixed
point and an untouched mesh would drift. ``rest_stable_weights`` raises those
few weights to zero (which only adds positive semidefinite terms to L).
Meshes whose cells are all semidefinite at rest keep their weights exactly
(the Botsch–Sorkine cactus and cylinder; the bar changes 8 of its 18,189, and
its results stay within 1e-5 of libigl's).

Only the cells that can change are evaluated: those of the *active* vertices,
the unknowns and their neighbours. A cell still sums over all of its edges,
fixed ones included, so its rotation is the true minimizer.
"""

import numpy as np
import scipy.sparse as sp

from .laplacian import laplacian_from_edges
from .pieces import finished
from .rotations import closest_rotation_pieces
from .scatter import scatter_sum

# The local step takes one Newton step from the previous iteration's rotations:
# no step counts as still moving (an infinite tolerance). It leaves an error of
# the order of the step's square, which exactness would spend a second full pass
# on nearly every cell to remove; the iteration does not need it: every step
# still raises tr(RᵀA) (or the SVD replaces it), so the energy keeps decreasing,
# the error shrinks with the steps as the iteration converges, and the fixed
# points are those of the exact local step.
_LOCAL_STEP_TOLERANCE = np.inf


def rest_stable_weights(rest, edges, weights):
    """Cotangent weights with the negative ones of indefinite rest cells set to zero.

    Parameters
    ----------
    rest : (n, 3) float64 rest positions
    edges : (k, 2) int64 unique edges
    weights : (k,) float64 cotangent weights

    Returns
    -------
    weights : (k,) float64, a copy; equal to the input where every cell is PSD
    """
    # A cell without a negative weight sums PSD outer products: only the others
    # (about a sixth of a scan's, none of a regular grid's) are examined.
    candidate = np.zeros(len(rest), dtype=bool)
    candidate[edges[weights < 0].ravel()] = True
    cells = np.flatnonzero(candidate)
    local = np.full(len(rest), -1, dtype=np.int64)
    local[cells] = np.arange(len(cells))
    ends = np.concatenate([edges[:, 0], edges[:, 1]])
    kept = candidate[ends]
    edge_of = np.concatenate([np.arange(len(edges))] * 2)[kept]
    vectors = rest[edges[edge_of, 0]] - rest[edges[edge_of, 1]]
    outer = weights[edge_of, None, None] * vectors[:, :, None] * vectors[:, None, :]
    covariances = scatter_sum(local[ends[kept]], outer, len(cells))
    eigenvalues = np.linalg.eigvalsh(covariances)
    indefinite = np.zeros(len(rest), dtype=bool)
    indefinite[cells] = eigenvalues[:, 0] < -1e-12 * np.abs(eigenvalues).max(axis=1)
    touched = indefinite[edges[:, 0]] | indefinite[edges[:, 1]]
    stable = weights.copy()
    stable[touched & (weights < 0)] = 0.0
    return stable


def _covariance_operator(cells, heads, spokes, spoke_sums, active, vertex_count):
    """C (3·cells, n) CSR: row b·cells + i holds c_ib at column active[i], −k_ijb at each head j.

    Parameters
    ----------
    cells : (t,) int64 cell of each half-edge, heads : (t,) int64 its head vertex
    spokes : (t, 3) float64 k_ij = w_ij e_ij, spoke_sums : (cells, 3) float64 c_i
    active : (cells,) int64 the cells' vertices, vertex_count : int
    """
    cell_count = len(active)
    order = np.argsort(cells, kind="stable")
    row_lengths = np.bincount(cells, minlength=cell_count) + 1
    starts = np.zeros(cell_count + 1, dtype=np.int64)
    np.cumsum(row_lengths, out=starts[1:])
    block = int(starts[-1])
    own = np.zeros(block, dtype=bool)
    own[starts[:-1]] = True
    indices = np.empty(block, dtype=np.int64)
    indices[own] = active
    indices[~own] = heads[order]
    data = np.empty((3, block))
    data[:, own] = spoke_sums.T
    data[:, ~own] = -spokes[order].T
    indptr = np.concatenate([starts[:-1] + component * block for component in range(3)])
    return sp.csr_matrix(
        (data.ravel(), np.tile(indices, 3), np.append(indptr, 3 * block)),
        shape=(3 * cell_count, vertex_count),
    )


class ArapTerms:
    """The bind-time operators of the ARAP energy restricted to the active cells.

    Parameters
    ----------
    rest : (n, 3) float64 rest positions
    edges : (k, 2) int64 unique edges
    weights : (k,) float64 cotangent weights w_ij
    active : (n,) bool, the vertices whose cells (rotations) are evaluated
    unknown : (u,) int64, the vertices whose global-step rows are needed (⊂ active)
    """

    def __init__(self, rest, edges, weights, active, unknown):
        vertex_count = len(rest)
        self.active = np.flatnonzero(active)
        local = np.full(vertex_count, -1, dtype=np.int64)
        local[self.active] = np.arange(len(self.active))
        cell_count = len(self.active)

        touching = active[edges[:, 0]] | active[edges[:, 1]]
        edges, weights = edges[touching], weights[touching]
        # Half-edges t → s for every active tail t: cell t sums over them.
        tails = np.concatenate([edges[:, 0], edges[:, 1]])
        heads = np.concatenate([edges[:, 1], edges[:, 0]])
        half_weights = np.concatenate([weights, weights])
        kept = active[tails]
        tails, heads, half_weights = tails[kept], heads[kept], half_weights[kept]
        rest_edges = rest[tails] - rest[heads]
        spokes = half_weights[:, None] * rest_edges
        spoke_sums = scatter_sum(local[tails], spokes, cell_count)

        # Component-major (row 3a + b holds entry (a, b) of every cell): A's rows
        # 3a…3a+2 are C v'_a reshaped to (3, cells), where C's row b·cells + i holds
        # c_ib at column i and −k_ijb at each column j. C is assembled in CSR form
        # directly (a row per cell and component: its own column, then its
        # spokes'), with one sort of the half-edges by cell and no COO pass.
        self._covariance_operator = _covariance_operator(
            local[tails], heads, spokes, spoke_sums, self.active, vertex_count
        )
        multiplicity = active[edges[:, 0]].astype(float) + active[edges[:, 1]]
        self._deformed_lengths = laplacian_from_edges(edges, multiplicity * weights, vertex_count)
        self._rest_term = float(np.dot(half_weights, (rest_edges**2).sum(axis=1)))

        # q_x = [x active] R_x c_x − Σ_{active i ∈ N(x)} R_i k_ix on every vertex x the
        # active cells touch, the unknowns first: q_xa = Q r_a, r_a the rotation rows
        # 3a…3a+2 flattened (R_iab at b·cells + i). Every active vertex is the head
        # of a half-edge from an unknown or its own active neighbour, so the heads
        # are all the rows.
        self.load_rows = np.concatenate([unknown, np.setdiff1d(heads, unknown)])
        self._unknown_count = len(unknown)
        # The same entries as A's operator, transposed: C's entry at (b·cells + i, x)
        # is the coefficient of R_i's row-b component in q_x. Cᵀ is C's own arrays
        # read by columns, not a copy: as fast as a transposed CSR copy (100k
        # vertices: 7.1 against 7.3 ms, 8.1 against 8.5 ms cache-cold), and C's
        # memory again (2.1M entries at 100k) is left to the bind.
        self._load_operator = self._covariance_operator.T

    @property
    def covariance_operator(self):
        """C (3·cells, n): the covariances' operator (``covariances``)."""
        return self._covariance_operator

    @property
    def deformed_lengths(self):
        """L₂ (n, n): Σ_a v′_aᵀ L₂ v′_a = Σ_ij w_ij ‖e′_ij‖² over the active cells."""
        return self._deformed_lengths

    @property
    def rest_term(self):
        """Σ_ij w_ij ‖e_ij‖² over the active cells: E's constant."""
        return self._rest_term

    @property
    def energy_scale(self):
        """Σ_ij |w_ij| ‖e_ij‖² at rest: the magnitude against which rounding is judged."""
        return abs(self._rest_term)

    def covariances(self, positions):
        """A_i of the active cells for `positions` (n, 3): (9, cells) component-major.

        Linear in the positions: the covariances of a displacement are the change it makes.
        """
        # One pass over C for the three columns: (C V′)ᵀ's row a is C v′_a, whose
        # (3, cells) reshape is A's rows 3a…3a+2.
        product = self._covariance_operator @ np.ascontiguousarray(positions)
        return np.ascontiguousarray(product.T).reshape(9, len(self.active))

    def _deformed_term(self, positions):
        return float(np.einsum("na,na->", positions, self._deformed_lengths @ positions))

    def energy(self, positions, loads):
        """E(positions, R) over the active cells, for the `loads` of R, without a local step.

        Parameters
        ----------
        positions : (n, 3) float64
        loads : (len(load_rows), 3) float64, ``loads(R)``
        """
        alignment = float(np.einsum("na,na->", positions[self.load_rows], loads))
        return self._deformed_term(positions) + self._rest_term - 2.0 * alignment

    def local_step(self, positions, previous=None, step_tolerance=None):
        """Rotations of the active cells for `positions` (n, 3), and the energy there.

        Parameters
        ----------
        positions : (n, 3) float64
        previous : (9, cells) component-major rotations to warm-start from, or None
        step_tolerance : float, rad, the rotations' Newton refinement stops below it
            (rotations.py); None: _LOCAL_STEP_TOLERANCE, one step

        Returns
        -------
        rotations : (9, cells) float64, component-major (row 3a + b holds R_ab)
        energy : float, E(positions, rotations) over the active cells
        """
        return finished(self.local_step_pieces(positions, previous, step_tolerance))

    def local_step_pieces(self, positions, previous=None, step_tolerance=None):
        """``local_step`` in pieces (pieces.py): a generator returning (rotations, energy).

        It yields "covariances" after the covariances (a sparse product),
        "rotations" after each block of cells (rotations.py:
        ``closest_rotation_pieces``) and "energy" after the energy.
        """
        if step_tolerance is None:
            step_tolerance = _LOCAL_STEP_TOLERANCE
        covariances = self.covariances(positions)
        yield "covariances"
        rotations = yield from closest_rotation_pieces(covariances, previous, step_tolerance)
        alignment = float(np.einsum("kn,kn->", rotations, covariances))
        energy = self._deformed_term(positions) + self._rest_term - 2.0 * alignment
        yield "energy"
        return rotations, energy

    def loads(self, rotations):
        """q(R) on ``load_rows``, (r, 3), for (9, cells) component-major rotations.

        Σ_i tr(R_iᵀ A_i(V')) = Σ_x v'_x · q_x for every V', and q = 2b at the unknowns.
        """
        # Column a is Q r_a, r_a = rows 3a…3a+2 flattened: one pass over Q for all three.
        # Written a column at a time: numpy's transposing copy into rows of three is
        # 4–5 times slower (50k cells: 1.84 against 0.39 ms), and every ARAP
        # iteration and Hessian product takes loads.
        flat = rotations.reshape(3, -1)
        columns = np.empty((flat.shape[1], 3))
        for axis in range(3):
            columns[:, axis] = flat[axis]
        return (self._load_operator @ columns)[self.load_rows]

    def right_hand_side(self, loads):
        """The global step's b at the unknowns, (u, 3), from ``loads(R)``."""
        return 0.5 * loads[: self._unknown_count]
