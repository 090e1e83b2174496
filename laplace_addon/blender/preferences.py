"""Add-on preferences, and the defaults used where they are absent.

Blender files ``AddonPreferences`` under the add-on's top-level module: the
extension package ``bl_ext.<repository>.laplace_deform`` when installed, the
checkout's folder name when loaded through the root shim, or ``laplace_addon``
when a script registers the sub-package itself. The sub-package sits one level
below that module, so dropping its last name component gives it in every case.
Scripts that never enable the add-on get ``DEFAULTS``.
"""

import dataclasses

import bpy

from ..core import BACKENDS, LSE_SOLVERS

_SUBPACKAGE = __package__.rpartition(".")[0]  # ….laplace_addon
ADDON_PACKAGE = _SUBPACKAGE.rpartition(".")[0] or _SUBPACKAGE

_BACKEND_ITEMS = {
    "auto": (
        "Automatic",
        "Per system: Supernodal for Naive binds under 55,000 free vertices (their updates "
        "need no solve), CHOLMOD where solves repeat (ARAP, LSE), SuperLU when neither is "
        "installed",
    ),
    "supernodal": (
        "Supernodal",
        "CHOLMOD's supernodal Cholesky (cvxopt): the fastest binds, slower repeated solves",
    ),
    "cholmod": ("CHOLMOD", "Sparse Cholesky (cholespy): the fastest solves"),
    "superlu": ("SuperLU", "SciPy's sparse LU, always available"),
}
_LSE_SOLVER_ITEMS = {
    "auto": (
        "Automatic",
        "Iterative on large meshes (from 20,000 free vertices), direct otherwise",
    ),
    "direct": (
        "Direct",
        "Factor LSE's system: every solve a back-substitution, but minutes and gigabytes "
        "to bind a 100k-vertex mesh",
    ),
    "iterative": (
        "Iterative",
        "Conjugate gradients: binds large meshes faster in half the memory; moving Empties "
        "costs the same, a script's deform with handle positions is slower",
    ),
}
_EMPTY_DISPLAY_ITEMS = [
    ("PLAIN_AXES", "Plain Axes", ""),
    ("ARROWS", "Arrows", ""),
    ("SPHERE", "Sphere", ""),
    ("CUBE", "Cube", ""),
]


@dataclasses.dataclass(frozen=True)
class Settings:
    """The preference values as plain data."""

    backend: str = "auto"
    lse_solver: str = "auto"
    warm_start: bool = True
    handle_display: str = "ARROWS"


DEFAULTS = Settings()


class LaplacePreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    backend: bpy.props.EnumProperty(
        name="Solver",
        description="Sparse factorization used to bind",
        items=[(name, *_BACKEND_ITEMS[name]) for name in BACKENDS],
        default=DEFAULTS.backend,
    )
    lse_solver: bpy.props.EnumProperty(
        name="LSE Solver",
        description="How the lse method solves its system",
        items=[(name, *_LSE_SOLVER_ITEMS[name]) for name in LSE_SOLVERS],
        default=DEFAULTS.lse_solver,
    )
    warm_start: bpy.props.BoolProperty(
        name="Warm Start",
        description="Live ARAP starts from the previous result: fewer iterations while dragging",
        default=DEFAULTS.warm_start,
    )
    handle_display: bpy.props.EnumProperty(
        name="Handle Empties",
        description="How Add Handle draws the Empties it creates",
        items=_EMPTY_DISPLAY_ITEMS,
        default=DEFAULTS.handle_display,
    )

    def draw(self, _context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "backend")
        layout.prop(self, "lse_solver")
        layout.prop(self, "warm_start")
        layout.prop(self, "handle_display")


def current():
    """The preferences of the enabled add-on as ``Settings``, or ``DEFAULTS``."""
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    preferences = getattr(addon, "preferences", None)
    if preferences is None:
        return DEFAULTS
    return Settings(
        backend=preferences.backend,
        lse_solver=preferences.lse_solver,
        warm_start=preferences.warm_start,
        handle_display=preferences.handle_display,
    )


CLASSES = (LaplacePreferences,)
