"""libigl's ARAP as a peer: ``igl.arap_precomputation`` and one ``igl.arap_solve`` iteration.

Spokes energy (``ARAP_ENERGY_TYPE_SPOKES``, the one this project's ARAP
minimizes) and ``max_iter = 1``. Constraints b = fixed ∪ handle with bc their
rest and target positions; the first guess is the rest shape with the
constraints moved, the same start as this project's ``deform(warm_start=False)``.
"""

import igl
import numpy as np


def constraints(case):
    """(b, bc): int32 indices of fixed ∪ handle and their (|b|, 3) target positions."""
    b = np.concatenate([case.fixed, case.handle]).astype(np.int32)
    bc = np.concatenate([case.vertices[case.fixed], case.targets])
    return b, bc


def first_guess(case, b, bc):
    """The rest shape with the constraints at their targets."""
    guess = case.vertices.copy()
    guess[b] = bc
    return guess


def precomputation(vertices, triangles, b, max_iter=1):
    """An ``igl.ARAPData`` for the spokes energy with `max_iter` iterations per solve."""
    data = igl.ARAPData()
    data.energy = igl.ARAP_ENERGY_TYPE_SPOKES
    data.max_iter = max_iter
    igl.arap_precomputation(vertices, triangles, 3, b, data)
    return data


class Libigl:
    """The libigl peer on one case; phases ``precompute`` and ``iteration``."""

    name = "libigl"
    phases = ("precompute", "iteration")

    def __init__(self, case):
        self.case = case
        self.vertices = np.ascontiguousarray(case.vertices)
        self.triangles = np.ascontiguousarray(case.triangles, dtype=np.int64)
        self.b, self.bc = constraints(case)
        self.guess = first_guess(case, self.b, self.bc)
        self.data = None
        self.result = None

    def setup(self, phase):
        if phase == "iteration" and self.data is None:
            self.run("precompute")

    def prepare(self, phase):
        pass

    def run(self, phase):
        if phase == "precompute":
            self.data = precomputation(self.vertices, self.triangles, self.b)
        else:
            self.result = igl.arap_solve(self.bc, self.data, self.guess)

    def close(self):
        pass

    def facts(self, converged=True):
        """Constraint miss of the last iteration, relative to the case's scale.

        `converged` is the systems' common signature (``Project.facts``); nothing
        here needs a converged solve.
        """
        if self.result is None:
            return {}
        miss = np.linalg.norm(self.result[self.b] - self.bc, axis=1).max()
        return {"constraint_miss": float(miss / self.case.scale)}
