"""This project's measurements on one case.

- ``bind_naive`` / ``bind_lse`` / ``bind_arap`` / ``bind_subspace``:
  ``LaplacianDeformer(...)`` for the case's fixed vertices and handle, as the
  extension's Bind builds it (Laplacian, systems, factorizations, and the
  responses to the handle's affine map).
- ``update_naive`` / ``update_lse`` / ``update_arap``: one handle update end to end
  through Blender (``live.py``): the Empty moved → the extension's handler →
  solve → positions in the mesh, evaluated; ``arap``'s as a drag in a window
  solves it: a drag's step of 1/``live.ARAP_DRAG_STEPS`` of the motion, its
  last, warm from the interactive shape solved (cold) at the pose before it;
  ``update_subspace`` the same with the reduced drag model (``bind_subspace``
  binds it: arap's bind and the model, ``drag_model="subspace"``).
- ``drag_synchronous`` / ``drag_coalesced``: ``live.DRAG_MOVES`` rapid Empty
  moves of a ``naive`` object, an update after each (``live.py``): solved at
  every update, or coalesced as interactive Blender does for solves slower than
  a frame (forced here), into one solve by the timer at the last pose.
- ``deform_naive`` / ``deform_lse``: the engine's part of it alone,
  ``deform_affine(motion)`` on a bound deformer, to show where an update's time goes.
- ``targets_naive`` / ``targets_lse``: ``deform(targets, warm_start=False)``, the
  handle given as positions rather than a map (scripts, the CLI): a backend solve,
  or for ``lse`` on large meshes its iterative solve from scratch.
- ``arap_iteration``: one L-BFGS local/global iteration, warm-started from the
  previous result (``deform(targets, interactive=True)`` with the interactive
  solve's count set to 1, after an untimed one): the cost of every iteration
  after the first, the unit of a drag's fixed budget.
- ``arap_first_iteration``: the same cold (``warm_start=False``), one
  iteration: the first guess (whatever the engine uses) plus one iteration,
  what a cold one-iteration solve costs beside libigl's from the rest shape.
- ``distortion_stretch`` / ``distortion_arap``: ``core.distortion.Distortion.of``
  the naive update's shape (the measure built once, as at bind), what each live solve adds when the
  ``distortion`` setting is on (to set beside ``update_naive``; nothing when off).
- ``floor_naive``: the raw backend solve of three right-hand sides of the naive
  system L̄ᵀL̄ on the free vertices, factored by ``core.factorize`` — the floor
  a ``naive`` update is compared with; ``floor_laplacian`` the same for the
  cotangent Laplacian L that ARAP's global step solves.

Only the update phases import ``bpy``, so the engine phases' memory is measured
in processes that hold the engine alone.
"""

import contextlib

import numpy as np

from laplace_addon.core import LaplacianDeformer, cotangent_laplacian, factorize, row_normalized
from laplace_addon.core.distortion import KINDS as DISTORTION_KINDS
from laplace_addon.core.distortion import Distortion
from laplace_addon.core.methods import arap as arap_method


@contextlib.contextmanager
def one_interactive_iteration():
    """``deform(interactive=True)`` runs a single L-BFGS iteration meanwhile."""
    saved = arap_method.INTERACTIVE_ITERATIONS
    arap_method.INTERACTIVE_ITERATIONS = 1
    try:
        yield
    finally:
        arap_method.INTERACTIVE_ITERATIONS = saved


BIND_METHODS = ("naive", "lse", "arap", "subspace")
UPDATE_METHODS = ("naive", "lse")
# Live updates through the extension: arap's as a window's drag solves it (live.py).
LIVE_METHODS = (*UPDATE_METHODS, "arap", "subspace")
# "subspace" is arap with the reduced drag model (drag_model="subspace").
INTERACTIVE_METHODS = ("arap", "subspace")
# Each drag model named, whatever "auto" would choose at the case's size.
ENGINE_OPTIONS = {
    "arap": {"drag_model": "iterations"},
    "subspace": {"method": "arap", "drag_model": "subspace"},
}
# The drags measure scheduling (how many solves an update sequence costs), so
# the cheapest method serves; coalescing is forced whatever its speed.
DRAG_METHOD = "naive"
DRAG_KINDS = ("synchronous", "coalesced")


def free_vertices(case):
    """Vertices that are neither fixed nor handle: the unknowns of every hard-constrained solve."""
    free = np.ones(len(case.vertices), dtype=bool)
    free[case.fixed] = False
    free[case.handle] = False
    return np.flatnonzero(free)


class Project:
    """This project on one case; see the module docstring for the phases."""

    name = "project"
    backend = "auto"
    phases = (
        *(f"bind_{m}" for m in BIND_METHODS),
        *(f"update_{m}" for m in LIVE_METHODS),
        *(f"drag_{k}" for k in DRAG_KINDS),
        *(f"deform_{m}" for m in UPDATE_METHODS),
        *(f"targets_{m}" for m in UPDATE_METHODS),
        "arap_iteration",
        "arap_first_iteration",
        *(f"distortion_{k}" for k in DISTORTION_KINDS),
        "floor_naive",
        "floor_laplacian",
    )

    def __init__(self, case):
        self.case = case
        self.targets = case.targets
        self.deformers = {}
        self.live = {}
        self.drags = set()
        self.floors = {}
        self.arap_one = None
        self.deformed = None
        self.distortions = {}
        self.result = None
        self.registered = None

    def deformer(self, method, **options):
        """Bound as the extension binds: the handle is one group moved by an affine map."""
        options = {"method": method, **ENGINE_OPTIONS.get(method, {}), **options}
        deformer = LaplacianDeformer(
            self.case.vertices, self.case.triangles, self.case.fixed, self.case.handle,
            affine_groups=np.zeros(len(self.case.handle), dtype=np.int64),
            backend=self.backend, **options,
        )  # fmt: skip
        deformer.prepare_drag()  # as the extension's Bind does
        return deformer

    def _floor_matrix(self, kind):
        laplacian = cotangent_laplacian(self.case.vertices, self.case.triangles)
        if kind == "naive":
            normalized = row_normalized(laplacian)
            laplacian = (normalized.T @ normalized).tocsr()
        free = free_vertices(self.case)
        return laplacian.tocsr()[free][:, free]

    def _live(self, method):
        """The Blender object bound for `method`, registering the add-on for the first one.

        It joins the current scene, which ``run.measure_case`` shares with Blender's
        modifier system (whose constructor resets it), so the two are sampled in turn.
        """
        if method not in self.live:
            import laplace_addon

            from .live import LiveUpdate

            if not self.live:
                laplace_addon.register()
                self.registered = laplace_addon
            self.live[method] = LiveUpdate(self.case, method)
        return self.live[method]

    def setup(self, phase):
        kind, _, method = phase.partition("_")
        if kind == "update":
            self._live(method)
        elif kind == "drag":
            self._live(DRAG_METHOD)
            self.drags.add(method)
        elif kind in ("deform", "targets") and method not in self.deformers:
            self.deformers[method] = self.deformer(method)
        elif kind == "distortion" and method not in self.distortions:
            if self.deformed is None:
                self.deformed = self.deformer("naive").deform_affine(self.case.motion[None])
            # Built once, as a binding builds it: a live solve pays only the measure.
            self.distortions[method] = Distortion(self.case.vertices, self.case.triangles, method)
        elif kind == "arap" and self.arap_one is None:
            self.arap_one = self.deformer("arap")
        elif kind == "floor" and method not in self.floors:
            self.floors[method] = factorize(self._floor_matrix(method), self.backend)
            # Three right-hand sides (x, y, z) of the load a handle move produces.
            self.floor_rhs = np.random.default_rng(0).standard_normal((self.floors[method].size, 3))

    def prepare(self, phase):
        kind, _, method = phase.partition("_")
        if kind == "update":
            self._park_others(method)
            self.live[method].reset()
        elif kind == "drag":
            self.live[DRAG_METHOD].reset()
        elif phase == "arap_iteration":
            with one_interactive_iteration():
                self.arap_one.deform(self.targets, warm_start=False, interactive=True)

    def _park_others(self, method):
        """Every other object's drag parked at rest (``LiveUpdate.park``) before `method`'s update.

        Left showing its interactive shape, an object would be converged by the
        next update outside a window: a solve of minutes on the large tier.
        """
        for other, live in self.live.items():
            if other != method and live.drags_interactively:
                live.park()

    def run(self, phase):
        kind, _, method = phase.partition("_")
        if kind == "bind":
            self.deformers[method] = self.deformer(method)
        elif kind == "update":
            self.live[method].move()
        elif kind == "drag":
            self.live[DRAG_METHOD].drag(coalesced=method == "coalesced")
        elif kind == "deform":
            self.deformers[method].deform_affine(self.case.motion[None])
        elif kind == "targets":
            # Cold: an iterative solve would start from the previous sample's answer.
            self.deformers[method].deform(self.targets, warm_start=False)
        elif phase in ("arap_iteration", "arap_first_iteration"):
            with one_interactive_iteration():
                self.result = self.arap_one.deform(
                    self.targets, warm_start=phase == "arap_iteration", interactive=True
                )
        elif kind == "distortion":
            self.distortions[method].of(self.deformed)
        else:
            self.floors[method].solve(self.floor_rhs)

    def close(self):
        """Unregister the add-on if this measurement registered it."""
        if self.registered is not None:
            self.registered.unregister()
            self.registered = None

    def facts(self, converged=True):
        """Per-method constraint misses, what the live updates wrote, the drags' solve counts.

        Without `converged` the ``arap`` update is not compared with the converged
        shape (the large tier: a converged solve of a million vertices takes minutes).
        """
        facts = {}
        for method, live in self.live.items():
            expected = None
            if method not in INTERACTIVE_METHODS or converged:
                if method not in self.deformers:
                    self.deformers[method] = self.deformer(method)
                expected = self.deformers[method].deform(self.targets)
            self._park_others(method)
            facts[f"update_{method}"] = live.check(expected)
            if method == DRAG_METHOD:
                for kind in sorted(self.drags):
                    facts[f"drag_{kind}"] = live.check_drag(expected, kind == "coalesced")
        if self.result is not None:
            facts["arap"] = {
                "constraint_miss": self.arap_one.residual(self.result, self.targets)
                / self.case.scale,
                "iterations": self.arap_one.stats.iterations,
            }
        for method, deformer in self.deformers.items():
            facts.setdefault(f"bind_{method}", {})["factorizations"] = deformer.stats.factorizations
            facts[f"bind_{method}"]["backend"] = deformer.stats.backend
            if method == "lse":
                facts["bind_lse"]["lse_solver"] = deformer.stats.lse_solver
                facts["bind_lse"]["cg_iterations"] = deformer.stats.bind_cg_iterations
        return facts


def with_backend(backend):
    """``Project`` with every factorization on `backend`, as system ``project@<backend>``.

    Measured beside ``project`` in one run, its phases are what the engine did
    before ``auto`` chose per system (``--compare-backend cholmod``). Live
    updates and drags bind through the add-on's preferences, not this option,
    so it has the engine's phases only.
    """
    engine = tuple(phase for phase in Project.phases if not phase.startswith(("update_", "drag_")))
    attributes = {"name": f"project@{backend}", "backend": backend, "phases": engine}
    return type(f"Project_{backend}", (Project,), attributes)
