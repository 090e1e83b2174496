"""L-BFGS directions with a factored system as the initial inverse Hessian.

    direction = −H_k r,   H_0 = Q⁻¹ (one back-substitution)

The two-loop recursion of [Nocedal 1980] over the last m pairs (s, y) of steps
and gradient changes, started from the factor's inverse instead of a scalar
multiple of the identity. ARAP (methods/arap.py) uses it so that its first
direction is exactly a local/global step [Liu, Bouaziz and Kavan 2017].

Inputs: gradients and steps are (u, 3) float64 arrays (any shape the inverse
accepts; inner products are over all entries).

With the images A s of the steps under a linear map A, and A H_0 given, the
same loops also give A times the direction, with no product with A: the
direction is H_0 v + Σ c_i s_i for the first loop's v, so its image is
A H_0 v + Σ c_i A s_i (the reduced drag model, arap_subspace.py, follows its
Gram matrix's product so).
"""

import numpy as np

from .inner import inner
from .pieces import finished

# The two loops yield after this many pairs (pieces.py), for a caller that runs
# them in slices: at 100k vertices eight pairs cost about a back-substitution.
PAIRS_PER_PIECE = 8
# Its callers' line search: Armijo's sufficient-decrease fraction, and the
# shortest step tried before an iteration stops as converged to rounding.
ARMIJO = 1e-4
SHORTEST_STEP = 1.0 / 64


class Lbfgs:
    """L-BFGS directions [Nocedal 1980] with the factored system as initial inverse Hessian.

    For fixed rotations the ARAP energy is quadratic in the unknowns with
    Hessian 4Q, so the initial direction −Q⁻¹ r (r = ¼∇E) is exactly the
    local/global step [Liu, Bouaziz and Kavan 2017]; the last `memory` pairs of
    steps s and gradient changes y correct it for how the rotations move with
    the positions. Pairs without positive curvature are skipped, which keeps
    every direction a descent direction.
    """

    def __init__(self, memory, inverse, image_of_inverse=None):
        """`image_of_inverse`, if given, is v ↦ A H_0 v for a linear map A whose image
        of each step ``update`` then takes too (``direction_and_image``)."""
        self.memory = memory
        self.inverse = inverse
        self.image_of_inverse = image_of_inverse
        self.pairs = []
        self.images = []  # A s of each pair's step, with image_of_inverse

    def direction(self, gradient):
        """−H_k g: (u, 3)."""
        return -finished(self.product_pieces(gradient))

    def direction_and_image(self, gradient):
        """(−H_k g, −A H_k g), A the map of ``image_of_inverse``: no product with A."""
        product, image = finished(self.product_pieces(gradient, with_image=True))
        return -product, -image

    def product_pieces(self, vector, with_image=False):
        """H_k v in pieces (pieces.py): a generator returning (u, 3), or with
        `with_image` (H_k v, A H_k v).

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
        image = self.image_of_inverse(q) if with_image else None
        yield "back-substitution"
        for count, ((step, change, rho), step_image, alpha) in enumerate(
            zip(pairs, self.images, reversed(alphas), strict=True), 1
        ):
            weight = alpha - rho * inner(change, product)
            product += weight * step
            if with_image:
                image += weight * step_image
            if count % PAIRS_PER_PIECE == 0 or count == len(pairs):
                yield "pairs"
        return (product, image) if with_image else product

    def update(self, step, change, image=None):
        """Keep the pair (s, y) if its curvature is positive; `image` is A s (see
        ``__init__``)."""
        curvature = inner(step, change)
        scale = np.sqrt(inner(step, step)) * np.sqrt(inner(change, change))
        if self.memory and curvature > 1e-10 * scale:
            self.pairs.append((step, change, 1.0 / curvature))
            self.images.append(image)
            del self.pairs[: -self.memory], self.images[: -self.memory]
