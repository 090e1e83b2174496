"""Wavefront OBJ positions and faces in file order, read and rewritten with numpy.

Blender's OBJ importer drops vertices that no face uses and splits the file per
``o``/``g`` object, so its vertex order is not the file's and per-vertex files
(``.sel``, index files) would point at the wrong vertices. This reader keeps
every ``v`` line as vertex ``i`` in the order of the file, and the writer
rewrites only the coordinates of those lines: faces, texture coordinates,
groups, materials and comments come out byte for byte, and the coordinates at
full float64 precision (Python's shortest round-trip form). Vertex normals
(``vn``) no longer match a deformed surface, so the writer drops them and their
references in the faces; viewers recompute them.

Everything works on the file's bytes as arrays: no Python loop over lines,
vertices or faces. Not handled: ``\\`` line continuations and comments on the
same line as a ``v`` or ``f`` statement.
"""

import dataclasses
import re

import numpy as np

_NEWLINE = ord("\n")
_WHITESPACE = np.array([ord(" "), ord("\t"), ord("\r"), ord("\n")], dtype=np.uint8)


@dataclasses.dataclass
class ObjFile:
    """An OBJ file's geometry and what the writer needs to rewrite it.

    vertices : (n, 3) float64, one row per ``v`` line, in file order
    polygon_corners : (k,) int64 0-based vertex index of every face corner
    polygon_sizes : (p,) int64 corners per ``f`` line (sums to k)
    """

    vertices: np.ndarray
    polygon_corners: np.ndarray
    polygon_sizes: np.ndarray
    text: bytes
    vertex_lines: np.ndarray  # line number of each ``v`` line
    face_lines: np.ndarray  # line number of each ``f`` line
    normal_lines: np.ndarray  # line number of each ``vn`` line
    vertex_line_tails: list  # bytes after the third coordinate (w, colours, "\r")

    def triangles(self):
        """(m, 3) int64 fan triangulation of the faces."""
        return fan_triangles(self.polygon_corners, self.polygon_sizes)


class ObjError(ValueError):
    """The file is not an OBJ this reader can use; the message says where."""


def fan_triangles(corners, sizes):
    """Triangles (c0, ci, ci+1) of each polygon: (Σ(size − 2), 3) int64."""
    sizes = np.asarray(sizes, dtype=np.int64)
    starts = np.cumsum(sizes) - sizes
    per_polygon = sizes - 2
    polygon = np.repeat(np.arange(len(sizes)), per_polygon)
    # Position of each triangle within its polygon: 0 … size − 3.
    local = np.arange(len(polygon)) - np.repeat(np.cumsum(per_polygon) - per_polygon, per_polygon)
    first = corners[starts[polygon]]
    return np.stack(
        [first, corners[starts[polygon] + local + 1], corners[starts[polygon] + local + 2]], axis=1
    ).astype(np.int64)


class _Tokens:
    """Whitespace-separated tokens of every line, located per byte."""

    def __init__(self, text):
        self.bytes = np.frombuffer(text, dtype=np.uint8)
        # Several arrays hold one number per byte of the file: 32-bit ones halve the memory.
        index = np.int32 if len(text) < 2**31 else np.int64
        newline = self.bytes == _NEWLINE
        # Line number of each byte; a line's "\n" belongs to that line.
        self.line = np.cumsum(newline, dtype=index) - newline
        self.line_count = int(newline.sum())
        space = np.isin(self.bytes, _WHITESPACE)
        before = np.concatenate([[True], space[:-1]])
        after = np.concatenate([space[1:], [True]])
        self.space = space
        self.starts = ~space & before
        self.ends = ~space & after
        started = np.cumsum(self.starts, dtype=index)
        self.position = np.arange(len(text), dtype=index)
        line_base = np.zeros(self.line_count + 1, dtype=index)
        line_start = np.flatnonzero(np.concatenate([[True], newline[:-1]]))
        line_base[self.line[line_start]] = started[line_start] - self.starts[line_start]
        # 1-based ordinal of the token a byte belongs to within its line (0: before the first).
        self.ordinal = started - line_base[self.line]
        self.count = np.bincount(self.line[self.starts], minlength=self.line_count)

    def keyword_lines(self, keyword):
        """Line numbers whose first token is exactly `keyword` (bytes)."""
        first = np.flatnonzero(self.starts & (self.ordinal == 1))
        size = len(keyword)
        candidates = first[first + size < len(self.bytes)]
        match = self.space[candidates + size]
        for offset, character in enumerate(keyword):
            match &= self.bytes[candidates + offset] == character
        return self.line[candidates[match]]

    def gather(self, lines_mask, keep):
        """The bytes where `keep` holds on the chosen lines, as one bytes string."""
        return self.bytes[lines_mask[self.line] & keep].tobytes()


def read_obj(path):
    """Read `path` as an :class:`ObjFile`; raises :class:`ObjError` naming the problem."""
    try:
        with open(path, "rb") as handle:
            text = handle.read()
    except OSError as error:
        raise ObjError(f"cannot read {path}: {error.strerror}") from None
    return parse_obj(text, str(path))


def parse_obj(text, name="<obj>"):
    """Parse OBJ `text` (bytes); see :func:`read_obj`."""
    if not text.endswith(b"\n"):
        text += b"\n"
    if b"\x00" in text[:4096]:
        raise ObjError(f"{name} is not a text OBJ file (binary data)")
    tokens = _Tokens(text)
    vertex_lines = tokens.keyword_lines(b"v")
    face_lines = tokens.keyword_lines(b"f")
    normal_lines = tokens.keyword_lines(b"vn")
    if len(vertex_lines) == 0:
        raise ObjError(f"{name} has no vertices ('v' lines)")
    short = vertex_lines[tokens.count[vertex_lines] < 4]
    if len(short):
        raise ObjError(f"{name} line {int(short[0]) + 1}: a vertex needs three coordinates")

    is_vertex_line = np.zeros(tokens.line_count, dtype=bool)
    is_vertex_line[vertex_lines] = True
    # End (inclusive) of each vertex line's fourth token, the last coordinate.
    fourth_end = np.full(tokens.line_count, -1, dtype=np.int64)
    last_coordinate = np.flatnonzero(tokens.ends & (tokens.ordinal == 4))
    fourth_end[tokens.line[last_coordinate]] = last_coordinate
    position = tokens.position
    # Keep the separator after "v" so that consecutive lines' numbers stay apart.
    coordinate_bytes = tokens.gather(
        is_vertex_line,
        ((tokens.ordinal == 1) & tokens.space)
        | ((tokens.ordinal >= 2) & (position <= fourth_end[tokens.line])),
    )
    try:
        vertices = np.array(coordinate_bytes.split()).astype(np.float64).reshape(-1, 3)
    except ValueError:
        raise ObjError(f"{name} has a vertex coordinate that is not a number") from None
    # What follows the last coordinate (w, colours, "\r"), up to and including the "\n".
    tails = tokens.gather(is_vertex_line, position > fourth_end[tokens.line])
    vertex_line_tails = tails.split(b"\n")[:-1]

    corners, sizes = _faces(tokens, face_lines, vertex_lines, len(vertices), name)
    return ObjFile(
        vertices=vertices,
        polygon_corners=corners,
        polygon_sizes=sizes,
        text=text,
        vertex_lines=vertex_lines,
        face_lines=face_lines,
        normal_lines=normal_lines,
        vertex_line_tails=vertex_line_tails,
    )


def _faces(tokens, face_lines, vertex_lines, vertex_count, name):
    if len(face_lines) == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    sizes = tokens.count[face_lines] - 1
    small = face_lines[sizes < 3]
    if len(small):
        raise ObjError(f"{name} line {int(small[0]) + 1}: a face needs at least three corners")
    is_face_line = np.zeros(tokens.line_count, dtype=bool)
    is_face_line[face_lines] = True
    corner_bytes = tokens.gather(
        is_face_line, ((tokens.ordinal == 1) & tokens.space) | (tokens.ordinal >= 2)
    )
    corner_tokens = np.array(corner_bytes.split())
    # A corner is "v", "v/vt", "v//vn" or "v/vt/vn"; the vertex is the part before "/".
    if b"/" in corner_bytes:
        corner_tokens = np.char.partition(corner_tokens, b"/")[:, 0]
    try:
        indices = corner_tokens.astype(np.int64)
    except ValueError:
        raise ObjError(f"{name} has a face corner that is not a vertex index") from None
    # Negative indices count back from the last vertex defined before the face.
    defined = np.searchsorted(vertex_lines, face_lines)
    defined_per_corner = np.repeat(defined, sizes)
    zero_based = np.where(indices < 0, defined_per_corner + indices, indices - 1)
    bad = (indices == 0) | (zero_based < 0) | (zero_based >= vertex_count)
    if bad.any():
        line = int(np.repeat(face_lines, sizes)[np.flatnonzero(bad)[0]]) + 1
        raise ObjError(f"{name} line {line}: a face uses a vertex that does not exist")
    return zero_based.astype(np.int64), sizes.astype(np.int64)


def obj_with_positions(obj, positions):
    """The bytes of `obj`'s file with its vertex coordinates replaced by `positions` (n, 3).

    Everything else is kept, except vertex normals (``vn`` lines and the normal
    part of face corners), which would describe the undeformed surface.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != obj.vertices.shape:
        raise ValueError(
            f"positions have shape {positions.shape}, the OBJ has {obj.vertices.shape}"
        )
    lines = np.array(obj.text.split(b"\n"), dtype=object)
    # Vertices that did not move keep their original text, so a diff shows only the edit.
    moved = np.flatnonzero((positions != obj.vertices).any(axis=1))
    fields = np.empty((len(moved), 4), dtype=object)
    # Python floats, whose repr is the shortest text that reads back to the same double.
    fields[:, :3] = positions[moved].astype(object)
    fields[:, 3] = np.array(obj.vertex_line_tails, dtype=object)[moved]
    formatted = (b"v %a %a %a%b\n" * len(moved)) % tuple(fields.ravel())
    lines[obj.vertex_lines[moved]] = formatted.split(b"\n")[:-1]
    if len(obj.normal_lines):
        faces = b"\n".join(lines[obj.face_lines])
        faces = re.sub(rb"(\S)/(-?\d*)/-?\d+", rb"\1/\2", faces)  # v/vt/vn → v/vt, v//vn → v/
        faces = re.sub(rb"/(?=\s|$)", b"", faces)  # v/ → v
        lines[obj.face_lines] = faces.split(b"\n")
        keep = np.ones(len(lines), dtype=bool)
        keep[obj.normal_lines] = False
        lines = lines[keep]
    return b"\n".join(lines.tolist())
