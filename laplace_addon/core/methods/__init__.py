"""One solver per method, behind one interface.

    solver = SOLVERS[method](problem, stats)       # bind: builds and factors its systems
    d_u = solver.deform(targets, warm_start=True, interactive=False)  # (h, 3) → (u, 3);
                                                   # only arap has a faster interactive shape
    d_u = solver.deform_affine(targets, transforms, warm_start=True)  # naive, lse only
    pieces = solver.refinement(targets)           # arap: the converged solve from the last
                                                   # result, a generator (core/refinement.py)
    solver.reset()                                 # forget the warm start

``problem`` is a ``Problem`` (problem.py); ``targets`` the handles' targets
in the order of ``problem.handles``; the result the displacement of
``problem.unknown`` from rest. A solver writes what it did into ``stats``
(a ``DeformerStats``): factorizations at bind, iterations per deform. It owns
whatever a warm start carries from one deform to the next. Methods whose
solution is linear in the handles' affine maps (``naive``, ``lse``) precompute
their responses at bind when ``problem.keep_affine_responses`` and have
``deform_affine``; ``response_bytes(problem)`` says what those would hold.
"""

from .arap import ArapSolver
from .lse import LseSolver
from .naive import NaiveSolver

SOLVERS = {"naive": NaiveSolver, "lse": LseSolver, "arap": ArapSolver}

__all__ = ["SOLVERS", "ArapSolver", "LseSolver", "NaiveSolver"]
