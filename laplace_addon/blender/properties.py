"""Per-object settings, ``obj.laplace_deform``: what scripts and the panel both edit.

The names are the public scripting surface (``anchor_group``, ``roi_group``,
``handles`` with ``vertex_group`` and ``empty``, ``method``, ``weights``,
``constraints``, ``soft_weight``, ``iterations``, ``tolerance``,
``keep_negative_weights``, ``drag_model``, ``symmetry``, ``symmetry_axis``, ``symmetry_tolerance``,
``output``, ``distortion``, ``live``). The rest is state written by the
operators: whether the object is bound, each handle's reference transform, and
the numbers the panel shows.

Handle matrices are stored as 16 floats in row-major order, in the mesh
object's local space (``mesh.matrix_world⁻¹ · empty.matrix_world``). All zeros
means "not recorded"; Add Handle, Bind and Apply record them.
"""

import bpy

from ..core import CONSTRAINTS, METHODS, WEIGHTS
from ..core.methods.arap import SUBSPACE_FROM
from ..core.options import DRAG_MODELS, SOFT_WEIGHT_RANGE, default
from ..core.symmetry import AXES, DEFAULT_TOLERANCE

_METHOD_ITEMS = {
    "naive": ("Naive", "The report's method: rest Laplacian coordinates, not rotation invariant"),
    "lse": ("LSE", "Laplacian Surface Editing [Sorkine et al. 2004]: implicit similarities"),
    "arap": ("ARAP", "As-Rigid-As-Possible [Sorkine and Alexa 2007]: local rotations, iterated"),
}
_WEIGHT_ITEMS = {
    "cotangent": ("Cotangent", "Cotangent weights: follow the surface's geometry"),
    "uniform": ("Uniform", "Uniform (graph) weights: follow only the connectivity"),
}
_CONSTRAINT_ITEMS = {
    "hard": ("Hard", "Anchors and handles are met exactly"),
    "soft": ("Soft", "Anchors and handles are weighted penalties (see Soft Weight)"),
}

_DRAG_MODEL_ITEMS = {
    "auto": (
        "Auto",
        f"Full below {SUBSPACE_FROM:,} free vertices (neither anchor nor handle), where its "
        "iterations keep up with a drag; Reduced from there on",
    ),
    "iterations": (
        "Full",
        "While dragging, ARAP iterations on the whole mesh: close to the converged shape, "
        "slow on large meshes",
    ),
    "subspace": (
        "Reduced",
        "While dragging, a reduced model built at Bind (blended affine controls, rotation "
        "clusters): fast whatever the mesh's size, but stiffer; the converged shape follows "
        "once the handles stop",
    ),
}


def _enum_items(names, labels, numbers=None):
    # The identifiers are the engine's own strings, so they pass straight through.
    # A .blend stores an enum's number, not its name: `numbers` keeps those of an
    # older list's items when a new one goes before them.
    if numbers is None:
        return [(name, *labels[name]) for name in names]
    return [(name, *labels[name], "NONE", numbers[name]) for name in names]


# "auto" joined the list first but is numbered last: files saved before it keep
# their Full (0) and Reduced (1).
_DRAG_MODEL_NUMBERS = {"iterations": 0, "subspace": 1, "auto": 2}


class LaplaceHandle(bpy.types.PropertyGroup):
    """One handle: a vertex group that follows an Empty."""

    vertex_group: bpy.props.StringProperty(
        name="Vertex Group", description="Vertices that follow the Empty"
    )
    # No poll or update callbacks here: the bpy 4.2 module crashes at exit when a
    # property holds a Python callback, even after unregistering. Any object's
    # transform can drive a handle; Add Handle makes an Empty.
    empty: bpy.props.PointerProperty(
        name="Empty",
        type=bpy.types.Object,
        description="Moving, rotating or scaling this object (an Empty) moves the handle vertices",
    )
    bind_matrix: bpy.props.FloatVectorProperty(
        name="Bind Matrix",
        size=16,
        default=(0.0,) * 16,
        options={"HIDDEN"},
        description="The Empty's transform in the mesh's local space at bind (row-major)",
    )
    solved_matrix: bpy.props.FloatVectorProperty(
        name="Solved Matrix",
        size=16,
        default=(0.0,) * 16,
        options={"HIDDEN"},
        description="The Empty's transform in the mesh's local space at the latest solve",
    )
    bound_group: bpy.props.StringProperty(
        name="Bound Group",
        options={"HIDDEN"},
        description="The vertex group this handle had at bind (empty if added since)",
    )
    bound_empty: bpy.props.PointerProperty(
        name="Bound Empty",
        type=bpy.types.Object,
        options={"HIDDEN"},
        description="The object that drove this handle at bind (none if added or deleted since)",
    )
    # Tells a deleted bound Empty (the pointer cleared) from a binding saved
    # before Empties were recorded, which has none to compare.
    bound_empty_recorded: bpy.props.BoolProperty(name="Bound Empty Recorded", options={"HIDDEN"})


class LaplaceDeformSettings(bpy.types.PropertyGroup):
    """Laplacian deformation settings and state of one mesh object."""

    anchor_group: bpy.props.StringProperty(
        name="Anchors", description="Vertex group that stays at rest"
    )
    roi_group: bpy.props.StringProperty(
        name="Region",
        description="Optional vertex group: only these vertices (and the handles) may move",
    )
    handles: bpy.props.CollectionProperty(type=LaplaceHandle, name="Handles")
    active_handle_index: bpy.props.IntProperty(name="Active Handle", min=0)
    method: bpy.props.EnumProperty(
        name="Method", items=_enum_items(METHODS, _METHOD_ITEMS), default="arap"
    )
    weights: bpy.props.EnumProperty(
        name="Weights", items=_enum_items(WEIGHTS, _WEIGHT_ITEMS), default="cotangent"
    )
    constraints: bpy.props.EnumProperty(
        name="Constraints", items=_enum_items(CONSTRAINTS, _CONSTRAINT_ITEMS), default="hard"
    )
    soft_weight: bpy.props.FloatProperty(
        name="Soft Weight",
        description="Penalty weight of anchors and handles with soft constraints",
        default=1.0,
        min=SOFT_WEIGHT_RANGE[0],
        max=SOFT_WEIGHT_RANGE[1],
        soft_max=100.0,
    )
    iterations: bpy.props.IntProperty(
        name="Iterations",
        description="ARAP: most Newton iterations of a converged solve (a cap: the tolerance "
        "decides)",
        default=default("max_iterations"),
        min=1,
        soft_max=1000,
    )
    tolerance: bpy.props.FloatProperty(
        name="Tolerance",
        description="ARAP: converged once no vertex moves by more than this fraction of the "
        "bounding-box diagonal in an iteration",
        default=default("tolerance"),
        min=0.0,
        precision=7,
    )
    keep_negative_weights: bpy.props.BoolProperty(
        name="Keep Negative Weights",
        description=(
            "ARAP with cotangent weights. Off: the negative weights of obtuse triangles are "
            "raised to zero, so the rest shape is the energy's minimum and small handle moves "
            "stay small. On: libigl's signed weights are kept, for comparing with it; a small "
            "move can then let the mesh slide away from its rest shape"
        ),
        default=False,
    )
    drag_model: bpy.props.EnumProperty(
        name="Drag",
        description="ARAP with hard constraints: the shape shown while a handle is dragged",
        items=_enum_items(DRAG_MODELS, _DRAG_MODEL_ITEMS, _DRAG_MODEL_NUMBERS),
        default=default("drag_model"),
    )
    symmetry: bpy.props.BoolProperty(
        name="Symmetry",
        description=(
            "For a mesh symmetric across a plane of its local axes: each handle's motion is "
            "mirrored onto the mirror images of its vertices, found at Bind"
        ),
        default=False,
    )
    symmetry_axis: bpy.props.EnumProperty(
        name="Axis",
        description="The local axis the mirror plane is normal to (Blender mirrors across X)",
        items=[(axis, axis, f"Mirror across the local {axis} axis") for axis in AXES],
        default="X",
    )
    symmetry_tolerance: bpy.props.FloatProperty(
        name="Tolerance",
        description=(
            "The farthest a vertex's mirror image may be from a vertex, as a fraction of the "
            "mesh's bounding-box diagonal"
        ),
        default=DEFAULT_TOLERANCE,
        min=1e-9,
        max=0.1,
        precision=6,
    )
    output: bpy.props.EnumProperty(
        name="Output",
        description="Where the deformed shape is written",
        items=[
            (
                "MESH",
                "Mesh",
                "The vertex positions; a mesh with shape keys writes its 'Laplace' shape key",
            ),
            (
                "SHAPE_KEY",
                "Shape Key",
                "A shape key 'Laplace' relative to the Basis (the rest shape), made at value 1: "
                "other keys blend on top, and keying its value animates the edit's strength",
            ),
        ],
        default="MESH",
    )
    distortion: bpy.props.EnumProperty(
        name="Distortion",
        description="With each solve, write the local distortion as point attributes",
        items=[
            ("none", "Off", "Write nothing (costs nothing)"),
            (
                "stretch",
                "Stretch",
                "Mean edge-length change |ℓ′/ℓ − 1| at each vertex (0.1: edges 10% longer or "
                "shorter)",
            ),
            (
                "arap",
                "ARAP Energy",
                "Each vertex's ARAP cell energy relative to the cell's size: also sees shear "
                "and bending",
            ),
        ],
        default="none",
    )
    # "color type|active colour attribute" before Show Distortion, "" while not shown.
    distortion_shown_from: bpy.props.StringProperty(
        name="Distortion Shown From", options={"HIDDEN"}
    )
    live: bpy.props.BoolProperty(
        name="Live",
        description="Re-solve whenever a bound handle's Empty moves, and on frame changes",
        default=True,
    )

    # State written by the operators and handlers, shown in the panel.
    is_bound: bpy.props.BoolProperty(name="Bound", options={"HIDDEN"})
    overlap_count: bpy.props.IntProperty(
        name="Overlap", description="Anchor vertices that are also in a handle group (handle wins)"
    )
    mirror_gap: bpy.props.FloatProperty(
        name="Mirror Gap",
        description="Symmetry: the largest gap found at Bind, as a fraction of the diagonal",
        precision=9,
    )
    bind_seconds: bpy.props.FloatProperty(name="Bind Time", unit="TIME_ABSOLUTE", precision=3)
    solve_seconds: bpy.props.FloatProperty(name="Solve Time", unit="TIME_ABSOLUTE", precision=3)
    last_iterations: bpy.props.IntProperty(name="Iterations Used")
    max_residual: bpy.props.FloatProperty(name="Largest Residual", precision=6)
    status: bpy.props.StringProperty(
        name="Status", description="Why the last live update did not solve, if it did not"
    )
    status_is_note: bpy.props.BoolProperty(
        name="Status Is a Note",
        options={"HIDDEN"},
        description="The status says why Live waits (Edit Mode), not that something is wrong",
    )


CLASSES = (LaplaceHandle, LaplaceDeformSettings)
