"""The benchmark's meshes, constraints and handle motions.

A *case* is a mesh with its constraints and one handle motion, shared by every
system measured on it, so the numbers are comparable:

- ``tube(n)``: an open cylinder of radius 1 and height 10 along z with about n
  vertices. The bottom ring is fixed; the top ring is the handle, bent a quarter
  turn: rotated 90° about the y axis through its centre, and moved to where the
  end of a quarter-circle arc of the tube's length would be (10·2/π, 0, 10·2/π),
  a large, length-preserving motion.
- ``igea``: the 134k-vertex scan (binary PLY of triangle strips), scaled so its
  tallest extent is 10 like the tubes' height: at the file's scale (0.1) its
  triangle areas (~1e-7) fall under the absolute single-precision thresholds of
  Blender's Laplacian Deform, which then finds no solution; a uniform scale
  changes no ratio. The lowest 5% of that extent is fixed, the highest 5% is
  the handle, rotated 45° about the next axis through its centroid and moved
  by 10% of the extent.

Readers for the files in ``../shared/meshes``: ``read_ply`` (binary little-endian,
``face`` or ``tristrips`` lists), ``read_off``, ``.obj`` (through the project's OBJ
reader), and the Botsch–Sorkine ``.sel`` (0 fixed, 1 free, 2 handle, one per
vertex) and ``.def`` (a 4×4 row-major affine matrix, p' = M·[p, 1]).
"""

import dataclasses
import pathlib

import numpy as np

from laplace_addon.core.validation import repeats_an_index
from laplace_addon.io import obj_text, transforms
from laplace_addon.io.ply_vertices import PLY_TYPES

TUBE_RADIUS = 1.0
TUBE_HEIGHT = 10.0
SHARED_MESHES = pathlib.Path(__file__).resolve().parent.parent.parent / "shared" / "meshes"


@dataclasses.dataclass
class Case:
    """One mesh with its constraints and handle motion.

    Attributes
    ----------
    name : str, e.g. "tube-10k"
    vertices : (n, 3) float64 rest positions
    triangles : (m, 3) int64
    fixed : (f,) int64, vertices held at rest
    handle : (h,) int64, vertices moved by ``motion``
    motion : (4, 4) float64 rigid transform applied to the handle's rest positions
    scale : float, the length errors are reported relative to (the tube's height)
    spec : dict, how a fresh process rebuilds this case (``build_case``)
    """

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    fixed: np.ndarray
    handle: np.ndarray
    motion: np.ndarray
    scale: float
    spec: dict

    @property
    def targets(self):
        """(h, 3) handle positions after the motion."""
        return transforms.apply_affine(self.motion, self.vertices[self.handle])


def rotation_about(axis, degrees, center, translation):
    """4×4 transform: rotate by `degrees` about `axis` through `center`, then translate."""
    return transforms.translation(translation) @ transforms.rotation_about(axis, degrees, center)


def tube_grid(vertex_count):
    """(rings, segments) of a tube with at least `vertex_count` vertices (within one ring).

    Ring spacing height/(rings − 1) ≈ arc spacing 2π·radius/segments, so the
    triangles are near-equilateral.
    """
    aspect = TUBE_HEIGHT / (2.0 * np.pi * TUBE_RADIUS)
    segments = max(3, round(np.sqrt(vertex_count / aspect)))
    rings = max(2, -(-vertex_count // segments))
    return rings, segments


def tube_mesh(rings, segments):
    """Vertices (rings·segments, 3) and triangles of an open tube, ring by ring from z = 0.

    Each ring is turned half a segment against the previous one, so splitting
    every quad the same way gives near-isosceles triangles.
    """
    ring = np.arange(rings)
    segment = np.arange(segments)
    angle = 2.0 * np.pi * (segment[None, :] + 0.5 * ring[:, None]) / segments
    z = np.broadcast_to(TUBE_HEIGHT * ring[:, None] / (rings - 1), angle.shape)
    vertices = np.stack(
        [TUBE_RADIUS * np.cos(angle), TUBE_RADIUS * np.sin(angle), z], axis=-1
    ).reshape(-1, 3)
    here = (ring[:-1, None] * segments + segment[None, :]).ravel()
    right = (ring[:-1, None] * segments + (segment[None, :] + 1) % segments).ravel()
    up, up_right = here + segments, right + segments
    # Counter-clockwise seen from outside: normals point away from the axis.
    triangles = np.concatenate(
        [np.stack([here, right, up], axis=1), np.stack([right, up_right, up], axis=1)]
    )
    return vertices, triangles.astype(np.int64)


def tube(vertex_count):
    """The tube case with about `vertex_count` vertices; see the module docstring."""
    rings, segments = tube_grid(vertex_count)
    vertices, triangles = tube_mesh(rings, segments)
    fixed = np.arange(segments, dtype=np.int64)
    handle = np.arange((rings - 1) * segments, rings * segments, dtype=np.int64)
    top = np.array([0.0, 0.0, TUBE_HEIGHT])
    arc_end = np.array([TUBE_HEIGHT * 2.0 / np.pi, 0.0, TUBE_HEIGHT * 2.0 / np.pi])
    motion = rotation_about([0.0, 1.0, 0.0], 90.0, top, arc_end - top)
    count = len(vertices)
    label = f"{count / 1000:.0f}k" if count >= 1000 else str(count)
    return Case(
        name=f"tube-{label}",
        vertices=vertices,
        triangles=triangles,
        fixed=fixed,
        handle=handle,
        motion=motion,
        scale=TUBE_HEIGHT,
        spec={"kind": "tube", "vertices": int(vertex_count)},
    )


def extreme_slabs(vertices, fraction):
    """Indices of the lowest and highest `fraction` of the tallest bounding-box extent."""
    lower, upper = vertices.min(axis=0), vertices.max(axis=0)
    axis = int(np.argmax(upper - lower))
    extent = upper[axis] - lower[axis]
    coordinate = vertices[:, axis]
    low = np.flatnonzero(coordinate <= lower[axis] + fraction * extent)
    high = np.flatnonzero(coordinate >= upper[axis] - fraction * extent)
    return low, high, axis, float(extent)


def scan(path, name):
    """A scanned mesh scaled to a tallest extent of 10: bottom 5% fixed, top 5% turned 45°."""
    vertices, triangles = read_mesh(path)
    # Only vertices in a triangle take part (a scan may carry loose points).
    used = np.zeros(len(vertices), dtype=bool)
    used[triangles.ravel()] = True
    _, _, _, extent = extreme_slabs(vertices[used], 0.05)
    vertices = vertices * (TUBE_HEIGHT / extent)
    fixed, handle, axis, extent = extreme_slabs(vertices[used], 0.05)
    fixed, handle = np.flatnonzero(used)[fixed], np.flatnonzero(used)[handle]
    turn_axis = np.eye(3)[(axis + 1) % 3]
    shift = 0.1 * extent * np.eye(3)[(axis + 2) % 3]
    motion = rotation_about(turn_axis, 45.0, vertices[handle].mean(axis=0), shift)
    return Case(
        name=name,
        vertices=vertices,
        triangles=triangles,
        fixed=fixed,
        handle=handle,
        motion=motion,
        scale=extent,
        spec={"kind": "scan", "path": str(path), "name": name},
    )


def build_case(spec):
    """Rebuild a case from its ``spec`` (used by the fresh measurement processes)."""
    if spec["kind"] == "tube":
        return tube(spec["vertices"])
    if spec["kind"] == "scan":
        return scan(pathlib.Path(spec["path"]), spec["name"])
    raise ValueError(f"unknown case kind {spec['kind']!r}")


# Readers ---------------------------------------------------------------------


def _ply_header(handle):
    elements = []
    if handle.readline().strip() != b"ply":
        raise ValueError("not a PLY file (no 'ply' magic line)")
    fmt = None
    while True:
        line = handle.readline()
        if not line:
            raise ValueError("PLY header has no end_header")
        words = line.decode("ascii").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            elements[-1][2].append(words[1:])
        elif words[0] == "end_header":
            return fmt, elements


def _strip_triangles(strip):
    """Triangles of a triangle-strip index list with −1 restarts, orientation kept."""
    restart = strip < 0
    position = np.arange(len(strip))
    start = np.maximum.accumulate(np.where(restart, position + 1, 0))
    a, b, c = strip[:-2], strip[1:-1], strip[2:]
    valid = (a >= 0) & (b >= 0) & (c >= 0)
    # Every other triangle of a strip is wound backwards.
    odd = ((position[:-2] - start[:-2]) % 2).astype(bool)
    triangles = np.stack([a, np.where(odd, c, b), np.where(odd, b, c)], axis=1)[valid]
    return triangles[~repeats_an_index(triangles)]


def read_ply(path):
    """Vertices (n, 3) float64 and triangles (m, 3) int64 of a binary little-endian PLY.

    Faces may be triangle ``face`` lists or ``tristrips`` (strips with −1 restarts).
    """
    with open(path, "rb") as handle:
        fmt, elements = _ply_header(handle)
        if fmt != "binary_little_endian":
            raise ValueError(f"{path}: only binary_little_endian PLY is read, got {fmt}")
        data = handle.read()
    offset = 0
    vertices, triangles = None, []
    for name, count, properties in elements:
        if all(p[0] != "list" for p in properties):
            dtype = np.dtype([(p[1], "<" + PLY_TYPES[p[0]]) for p in properties])
            table = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
            offset += dtype.itemsize * count
            if name == "vertex":
                vertices = np.stack([table[c] for c in ("x", "y", "z")], axis=1).astype(np.float64)
            continue
        if len(properties) != 1:
            raise ValueError(f"{path}: element {name!r} mixes lists and other properties")
        _, count_type, index_type, _ = properties[0]
        count_dtype = np.dtype("<" + PLY_TYPES[count_type])
        index_dtype = np.dtype("<" + PLY_TYPES[index_type])
        if name == "face":
            # Triangle faces are fixed-size records (3, i, j, k): read them as one table.
            record = np.dtype([("count", count_dtype), ("index", index_dtype, 3)])
            table = np.frombuffer(data, dtype=record, count=count, offset=offset)
            if (table["count"] != 3).any():
                raise ValueError(f"{path}: only triangle faces are read")
            triangles.append(table["index"].astype(np.int64))
            offset += record.itemsize * count
        elif name == "tristrips":
            for _ in range(count):
                length = int(np.frombuffer(data, dtype=count_dtype, count=1, offset=offset)[0])
                offset += count_dtype.itemsize
                strip = np.frombuffer(data, dtype=index_dtype, count=length, offset=offset)
                offset += index_dtype.itemsize * length
                triangles.append(_strip_triangles(strip.astype(np.int64)))
        else:
            raise ValueError(f"{path}: unsupported list element {name!r}")
    if vertices is None:
        raise ValueError(f"{path}: no vertex element")
    triangles = np.concatenate(triangles) if triangles else np.empty((0, 3), dtype=np.int64)
    return vertices, triangles


def read_off(path):
    """Vertices (n, 3) float64 and triangles (m, 3) int64 of an ASCII OFF file."""
    words = pathlib.Path(path).read_text().split()
    if words[0] != "OFF":
        raise ValueError(f"{path}: not an OFF file")
    vertex_count, face_count = int(words[1]), int(words[2])
    start = 4
    vertices = np.array(words[start : start + 3 * vertex_count], dtype=np.float64).reshape(-1, 3)
    rest = np.array(words[start + 3 * vertex_count :], dtype=np.int64)
    faces = rest[: 4 * face_count].reshape(-1, 4)
    if (faces[:, 0] != 3).any():
        raise ValueError(f"{path}: only triangle faces are read")
    return vertices, faces[:, 1:]


def read_mesh(path):
    """Vertices and triangles of a .ply, .off or .obj file (polygons fan-triangulated)."""
    suffix = pathlib.Path(path).suffix.lower()
    if suffix == ".ply":
        return read_ply(path)
    if suffix == ".off":
        return read_off(path)
    if suffix == ".obj":
        obj = obj_text.read_obj(path)
        return obj.vertices, obj.triangles()
    raise ValueError(f"{path}: unsupported mesh format {suffix!r}")
