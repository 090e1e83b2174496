"""The ``deform`` command line, parsed into a checked plan (no ``bpy``).

``parse(argv)`` returns a :class:`DeformPlan` or raises :class:`UsageError`
(exit code 2) for a command line that cannot mean anything, and
:class:`~laplace_addon.io.selection_files.SelectionError` (exit code 1) for a
motion file it cannot use. Whether a file exists and a mesh is readable is the
runner's business.

Handle motion is positional: ``--handle`` starts a handle, and the motion
options after it (``--def``, ``--translate``, ``--rotate``, ``--scale``) move that
handle, composed in the order given. With ``--sel`` the selection's handle is
the one moved, by the motion options given before any ``--handle``.
"""

import argparse
import dataclasses
import math
import os
from pathlib import Path

import numpy as np

from ..core.options import OFFERED, DeformOptions, choices, default, meaning
from ..io import selection_files, transforms

MESH_FORMATS = (".obj", ".ply", ".stl")
FORMATS = (*MESH_FORMATS, ".blend")

EXIT_OK = 0
EXIT_BAD_INPUT = 1
EXIT_USAGE = 2
EXIT_WRITE_FAILED = 3


class UsageError(Exception):
    """A command line that cannot be carried out as written."""


@dataclasses.dataclass
class MotionStep:
    """One step of a handle's motion: a fixed matrix, or one relative to the handle's centroid."""

    kind: str  # "matrix" | "translate" | "rotate" | "scale"
    matrix: np.ndarray = None  # "matrix": (4, 4); "rotate": (3, 3) rotation
    vector: np.ndarray = None  # "translate": (3,) offset
    factor: float = 1.0  # "scale"
    text: str = ""  # how the user wrote it, for messages and --json

    def at(self, center):
        """This step as a (4, 4) affine map, turning and scaling about `center`."""
        if self.kind == "matrix":
            return self.matrix
        if self.kind == "translate":
            return transforms.translation(self.vector)
        if self.kind == "rotate":
            return transforms.about(self.matrix, center)
        return transforms.about(self.factor * np.identity(3), center)


@dataclasses.dataclass
class HandleSpec:
    """A handle: its vertices (an index file or vertex group; None: the ``.sel`` handle)."""

    source: str | None
    steps: list = dataclasses.field(default_factory=list)

    def motion(self, rest_points):
        """The (4, 4) map for this handle, rotations and scales about its rest centroid."""
        center = rest_points.mean(axis=0)
        matrix = np.identity(4)
        for step in self.steps:
            matrix = step.at(center) @ matrix
        return matrix

    @property
    def label(self):
        return self.source if self.source is not None else "the .sel handle"


@dataclasses.dataclass
class DeformPlan:
    """Everything ``deform`` was asked to do, checked for consistency."""

    inputs: list
    outputs: list
    object_name: str | None
    sel: Path | None
    anchors: str | None
    roi: str | None
    handles: list
    options: DeformOptions  # the engine's; those outside OFFERED["cli"] keep their defaults
    json: bool
    progress: bool | None  # None: when stderr is a terminal
    y_up: bool = False  # mesh files are Y-up: convert where they meet a .blend


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are exceptions, so the caller prints one line."""

    def error(self, message):
        raise UsageError(message)


def _finite(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _positive(text):
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number")
    return value


def _non_negative(text):
    value = _finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative")
    return value


def _whole_positive(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is less than 1")
    return value


class _StartHandle(argparse.Action):
    def __call__(self, parser, namespace, value, option_string=None):
        namespace.handles = [*namespace.handles, HandleSpec(value)]


class _MotionAction(argparse.Action):
    """Append a motion step to the latest ``--handle`` (or to the ``.sel`` handle)."""

    def __call__(self, parser, namespace, values, option_string=None):
        step = self.step(values, option_string)
        if namespace.handles:
            namespace.handles[-1].steps.append(step)
        else:
            namespace.sel_steps = [*namespace.sel_steps, step]

    def step(self, values, option_string):
        text = " ".join([option_string, *map(str, np.atleast_1d(values))])
        if option_string == "--translate":
            return MotionStep("translate", vector=np.array(values), text=text)
        if option_string == "--scale":
            return MotionStep("scale", factor=values, text=text)
        if option_string == "--def":
            return MotionStep("matrix", matrix=selection_files.read_def(values), text=text)
        axis, degrees = values
        try:
            unit = transforms.axis_vector(axis)
            angle = _finite(degrees)
        except (ValueError, argparse.ArgumentTypeError) as error:
            raise UsageError(f"--rotate {axis} {degrees}: {error}") from None
        return MotionStep("rotate", matrix=transforms.rotation(unit, angle), text=text)


def _engine_help(name):
    return f"{meaning(name)} (default {default(name)})"


def build_parser():
    """The ``python -m laplace_addon`` argument parser (one command, ``deform``)."""
    parser = _Parser(
        prog="python -m laplace_addon",
        description="Laplacian surface editing from the command line.",
    )
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    deform = commands.add_parser(
        "deform",
        help="deform meshes with anchors and moved handles",
        description=(
            "Deform each INPUT (.obj .ply .stl .blend) keeping anchors at rest and moving "
            "handles; write the result to OUTPUT. Motion options apply to the latest "
            "--handle, or with --sel to its handle."
        ),
        epilog=(
            "exit codes: 0 done, 1 bad input (nothing written), 2 bad command line, "
            "3 an output could not be written"
        ),
    )
    parser.deform_parser = deform
    deform.set_defaults(handles=[], sel_steps=[])
    deform.add_argument("inputs", nargs="+", metavar="INPUT", help="mesh file(s) to deform")
    deform.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUTPUT",
        help="output file, or a directory (required for several inputs; ends with /)",
    )
    deform.add_argument("--format", choices=FORMATS, help="output format inside a directory")
    deform.add_argument("--object", metavar="NAME", help="mesh object to deform in a .blend")
    deform.add_argument(
        "--y-up",
        action="store_true",
        help="mesh files are Y-up: turn them to Blender's Z-up into a .blend and back out of "
        "one (default: no axis conversion anywhere)",
    )

    selection = deform.add_argument_group("selection")
    selection.add_argument(
        "--sel", type=Path, metavar="FILE", help="Botsch–Sorkine .sel: 0 fixed, 1 free, 2 handle"
    )
    selection.add_argument(
        "--anchors", metavar="FILE|GROUP", help="fixed vertices: index file or vertex group"
    )
    selection.add_argument(
        "--roi", metavar="FILE|GROUP", help="the only vertices allowed to move (default: all)"
    )
    selection.add_argument(
        "--handle",
        action=_StartHandle,
        metavar="FILE|GROUP",
        help="start a handle (index file or vertex group); repeat for several",
    )

    motion = deform.add_argument_group("handle motion (about the handle's rest centroid)")
    motion.add_argument("--def", action=_MotionAction, metavar="FILE", help="4×4 .def matrix")
    motion.add_argument(
        "--translate", action=_MotionAction, nargs=3, type=_finite, metavar=("X", "Y", "Z")
    )
    motion.add_argument(
        "--rotate",
        action=_MotionAction,
        nargs=2,
        metavar=("AXIS", "DEGREES"),
        help="AXIS: x, y, z or X,Y,Z",
    )
    motion.add_argument("--scale", action=_MotionAction, type=_positive, metavar="S")

    solver = deform.add_argument_group("method")
    solver.add_argument(
        "--method",
        choices=choices("method"),
        default=default("method"),
        help=_engine_help("method"),
    )
    solver.add_argument(
        "--weights",
        choices=choices("weights"),
        default=default("weights"),
        help=_engine_help("weights"),
    )
    solver.add_argument(
        "--iterations",
        dest="max_iterations",
        type=_whole_positive,
        metavar="N",
        default=default("max_iterations"),
        help=_engine_help("max_iterations"),
    )
    solver.add_argument(
        "--tolerance",
        type=_non_negative,
        default=default("tolerance"),
        help=_engine_help("tolerance"),
    )
    solver.add_argument(
        "--soft-weight",
        type=_positive,
        metavar="W",
        help="soft constraints, the penalty W² ‖v′ − u‖², instead of exact ones",
    )
    solver.add_argument(
        "--backend",
        choices=choices("backend"),
        default=default("backend"),
        help=_engine_help("backend"),
    )
    solver.add_argument(
        "--no-scale-correction",
        dest="scale_correction",
        action="store_false",
        help="lse: keep the linearized similarities' scale",
    )
    solver.add_argument(
        "--lse-solver",
        choices=choices("lse_solver"),
        default=default("lse_solver"),
        help="lse: factor its system (direct) or solve it by preconditioned conjugate gradients "
        "(iterative: less memory and a faster bind on large meshes); auto: iterative from "
        "20k unknown vertices",
    )
    solver.add_argument(
        "--keep-negative-weights",
        action="store_true",
        help="arap: keep obtuse angles' negative cotangent weights, as libigl does, instead of "
        "raising them to zero (with them a small move can let the mesh slide from rest)",
    )

    report = deform.add_argument_group("output")
    report.add_argument("--json", action="store_true", help="one JSON object per input on stdout")
    report.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    return parser


def parse(argv):
    """The :class:`DeformPlan` for command-line arguments `argv` (without the program name)."""
    arguments = build_parser().parse_args(argv)
    inputs = [Path(name) for name in arguments.inputs]
    for path in inputs:
        if path.suffix.lower() not in FORMATS:
            raise UsageError(
                f"{path}: unsupported format {path.suffix or '(none)'!r}; use " + ", ".join(FORMATS)
            )
    blend_inputs = [path for path in inputs if path.suffix.lower() == ".blend"]
    if arguments.object and len(blend_inputs) < len(inputs):
        raise UsageError("--object names a mesh object inside a .blend; every INPUT must be one")

    handles = arguments.handles
    if arguments.sel is not None:
        if arguments.anchors or arguments.roi or handles:
            raise UsageError(
                "--sel already gives anchors, region and handle; drop "
                "--anchors/--roi/--handle or drop --sel"
            )
        handles = [HandleSpec(None, arguments.sel_steps)]
    elif arguments.sel_steps:
        raise UsageError(
            f"{arguments.sel_steps[0].text.split()[0]} must follow a --handle (or use --sel)"
        )
    if not handles:
        raise UsageError("nothing to move: give --sel FILE or at least one --handle")
    for number, handle in enumerate(handles, start=1):
        if not handle.steps:
            raise UsageError(
                f"handle {number} ({handle.label}) has no motion: give --def, "
                "--translate, --rotate or --scale after it"
            )

    outputs = _outputs(inputs, arguments.output, arguments.format)
    return DeformPlan(
        inputs=inputs,
        outputs=outputs,
        object_name=arguments.object,
        sel=arguments.sel,
        anchors=arguments.anchors,
        roi=arguments.roi,
        handles=handles,
        options=_engine_options(arguments),
        json=arguments.json,
        progress=arguments.progress,
        y_up=arguments.y_up,
    )


def _engine_options(arguments):
    """The :class:`DeformOptions` the command line asks for; an invalid one is a usage error.

    ``constraints`` has no option of its own: ``--soft-weight`` asks for soft ones.
    """
    soft_weight = arguments.soft_weight
    # Every option the CLI offers, by the name argparse stores it under.
    chosen = {name: getattr(arguments, name) for name in OFFERED["cli"] if name != "constraints"}
    chosen["constraints"] = "hard" if soft_weight is None else "soft"
    chosen["soft_weight"] = default("soft_weight") if soft_weight is None else soft_weight
    try:
        return DeformOptions(**chosen)
    except ValueError as error:
        # The message names the option as the engine does; say which flag set it.
        named = [name for name in chosen if str(error).startswith(name)]
        flag = engine_flags().get(named[0] if named else None, "")
        raise UsageError(f"{flag + ': ' if flag else ''}{error}") from None


def engine_flags():
    """{engine option name: the ``deform`` flag that sets it}, read from the parser itself."""
    deform = build_parser().deform_parser
    names = {field for field in DeformOptions.__dataclass_fields__}
    return {
        action.dest: action.option_strings[0]
        for action in deform._actions
        if action.dest in names and action.option_strings
    }


def _outputs(inputs, output, output_format):
    """One output path per input: OUTPUT itself, or INPUT's name inside directory OUTPUT."""
    into_directory = output.endswith(("/", os.sep)) or Path(output).is_dir() or len(inputs) > 1
    if not into_directory:
        if output_format:
            raise UsageError("--format is for a directory OUTPUT; give the file's extension")
        path = Path(output)
        if path.suffix.lower() not in FORMATS:
            raise UsageError(
                f"-o {output}: unsupported format {path.suffix or '(none)'!r}; "
                "use " + ", ".join(FORMATS) + ", or a directory ending in /"
            )
        return [path]
    directory = Path(output)
    if directory.exists() and not directory.is_dir():
        raise UsageError(f"-o {output}: several inputs need a directory, and this is a file")
    outputs = [directory / (path.stem + (output_format or path.suffix.lower())) for path in inputs]
    seen = {}
    for source, target in zip(inputs, outputs, strict=True):
        if target in seen:
            raise UsageError(f"{seen[target]} and {source} would both be written to {target}")
        seen[target] = source
    return outputs
