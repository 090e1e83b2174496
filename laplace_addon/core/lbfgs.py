"""L-BFGS directions with a factored system as the initial inverse Hessian.

    direction = −H_k r,   H_0 = Q⁻¹ (one back-substitution)

The two-loop recursion of [Nocedal 1980] over the last m pairs (s, y) of steps
and gradient changes, started from the factor's inverse instead of a scalar
multiple of the identity. ARAP (methods/arap.py) uses it so that its first
direction is exactly a local/global step [Liu, Bouaziz and Kavan 2017].

Inputs: gradients and steps are (u, 3) float64 arrays (any shape the inverse
accepts; inner products are over all entries).
"""

import numpy as np

from .inner import inner
from .pieces import finished

# The two loops yield after this many pairs (pieces.py), for a caller that runs
# them in slices: at 100k vertices eight pairs cost about a back-substitution.
PAIRS_PER_PIECE = 8


class Lbfgs:
    """L-BFGS directions [Nocedal 1980] with the factored system as initial inverse Hessian.

    For fixed rotations the ARAP energy is quadratic in the unknowns with
    Hessian 4Q, so the initial direction −Q⁻¹ r (r = ¼∇E) is exactly the
    local/global step [Liu, Bouaziz and Kavan 2017]; the last `memory` pairs of
    steps s and gradient changes y correct it for how the rotations move with
    the positions. Pairs without positive curvature are skipped, which keeps
    every direction a descent direction.
    """

    def __init__(self, memory, inverse):
        self.memory = memory
        self.inverse = inverse
        self.pairs = []

    def direction(self, gradient):
        """−H_k g: (u, 3)."""
        return -finished(self.product_pieces(gradient))

    def product_pieces(self, vector):
        """H_k v in pieces (pieces.py): a generator returning (u, 3).

        Nocedal's two loops over the pairs, yielding "pairs" after each
        PAIRS_PER_PIECE pairs (or the last) of either loop and "back-substitution"
        after the initial inverse between them. Without pairs: the inverse's v.
        """
        pairs = self.pairs
        q = vector.copy()
        alphas = []
        for count, (step, change, rho) in enumerate(reversed(pairs), 1):
            alphas.append(rho * inner(step, q))
            q -= alphas[-1] * change
            if count % PAIRS_PER_PIECE == 0 or count == len(pairs):
                yield "pairs"
        product = self.inverse(q)
        yield "back-substitution"
        for count, ((step, change, rho), alpha) in enumerate(
            zip(pairs, reversed(alphas), strict=True), 1
        ):
            product += (alpha - rho * inner(change, product)) * step
            if count % PAIRS_PER_PIECE == 0 or count == len(pairs):
                yield "pairs"
        return product

    def update(self, step, change):
        curvature = inner(step, change)
        scale = np.sqrt(inner(step, step)) * np.sqrt(inner(change, change))
        if self.memory and curvature > 1e-10 * scale:
            self.pairs.append((step, change, 1.0 / curvature))
            del self.pairs[: -self.memory]
