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

import codecs
import dataclasses
import re

import numpy as np

_NEWLINE = ord("\n")
# Python's bytes.split() separates on exactly these, so the tokens located here
# and the numbers split out of them always agree (the OBJ spec names space and
# tab; editors also leave "\r", form feeds and vertical tabs).
_WHITESPACE = np.frombuffer(b" \t\n\r\x0b\x0c", dtype=np.uint8)
# The file is read in blocks of whole lines of about this size: the per-byte
# arrays of one block are temporaries, so memory stays a small multiple of the
# file's size (about 3x) whatever its length.
_BLOCK_BYTES = 1 << 18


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
    text: bytes  # the whole file
    vertex_lines: np.ndarray  # line number of each ``v`` line
    face_lines: np.ndarray  # line number of each ``f`` line
    normal_lines: np.ndarray  # line number of each ``vn`` line
    vertex_line_tails: list  # bytes after the third coordinate (w, colours, "\r")
    prefix: bytes = b""  # the UTF-8 byte-order mark when the file starts with one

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


def _blocks(text, start=0):
    """(start, end) byte ranges of whole lines of `text` from `start`, ~``_BLOCK_BYTES`` each."""
    while start < len(text):
        newline = text.find(b"\n", start + _BLOCK_BYTES)
        end = len(text) if newline < 0 else newline + 1
        yield start, end
        start = end


class _Tokens:
    """Whitespace-separated tokens of every line of one block, located per byte.

    `text` ends with a newline; its line numbers count from 0.
    """

    def __init__(self, text):
        self.bytes = np.frombuffer(text, dtype=np.uint8)
        newline = self.bytes == _NEWLINE
        # Line number of each byte; a line's "\n" belongs to that line.
        self.line = np.cumsum(newline, dtype=np.int32) - newline
        self.line_count = int(newline.sum())
        space = np.isin(self.bytes, _WHITESPACE)
        before = np.concatenate([[True], space[:-1]])
        after = np.concatenate([space[1:], [True]])
        self.space = space
        self.starts = ~space & before
        self.ends = ~space & after
        started = np.cumsum(self.starts, dtype=np.int32)
        self.position = np.arange(len(text), dtype=np.int32)
        line_base = np.zeros(self.line_count + 1, dtype=np.int32)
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
        return self.line[candidates[match]].astype(np.int64)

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
    prefix = codecs.BOM_UTF8 if text.startswith(codecs.BOM_UTF8) else b""
    if b"\x00" in text[len(prefix) : 4096]:
        raise ObjError(f"{name} is not a text OBJ file (binary data)")
    parts = []
    first_line = 0
    for start, end in _blocks(text, len(prefix)):
        block = text[start:end]
        if not block.endswith(b"\n"):
            block += b"\n"
        part = _parse_block(block, first_line, name)
        parts.append(part)
        first_line += part["line_count"]
    if not parts:  # an empty file
        raise ObjError(f"{name} has no vertices ('v' lines)")
    vertex_lines = np.concatenate([part["vertex_lines"] for part in parts])
    if len(vertex_lines) == 0:
        raise ObjError(f"{name} has no vertices ('v' lines)")
    vertices = np.concatenate([part["vertices"] for part in parts])
    face_lines = np.concatenate([part["face_lines"] for part in parts])
    sizes = np.concatenate([part["sizes"] for part in parts])
    indices = np.concatenate([part.pop("indices") for part in parts])
    corners = _resolve_corners(indices, sizes, face_lines, vertex_lines, len(vertices), name)
    return ObjFile(
        vertices=vertices,
        polygon_corners=corners,
        polygon_sizes=sizes,
        text=text,
        vertex_lines=vertex_lines,
        face_lines=face_lines,
        normal_lines=np.concatenate([part["normal_lines"] for part in parts]),
        vertex_line_tails=[tail for part in parts for tail in part["tails"]],
        prefix=prefix,
    )


def _parse_block(text, first_line, name):
    """Vertices, tails and raw face indices of one block of whole lines (ending in "\n")."""
    tokens = _Tokens(text)
    vertex_lines = tokens.keyword_lines(b"v")
    face_lines = tokens.keyword_lines(b"f")
    normal_lines = tokens.keyword_lines(b"vn")
    short = vertex_lines[tokens.count[vertex_lines] < 4]
    if len(short):
        line = first_line + int(short[0]) + 1
        raise ObjError(f"{name} line {line}: a vertex needs three coordinates")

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

    sizes = tokens.count[face_lines] - 1
    small = face_lines[sizes < 3]
    if len(small):
        line = first_line + int(small[0]) + 1
        raise ObjError(f"{name} line {line}: a face needs at least three corners")
    indices = _corner_indices(tokens, face_lines, name)
    return {
        "line_count": tokens.line_count,
        "vertex_lines": vertex_lines + first_line,
        "vertices": vertices,
        "tails": tails.split(b"\n")[:-1],
        "face_lines": face_lines + first_line,
        "sizes": sizes.astype(np.int64),
        "indices": indices,
        "normal_lines": normal_lines + first_line,
    }


def _corner_indices(tokens, face_lines, name):
    """The (k,) int64 vertex index of every corner of the block's faces, as written (1-based)."""
    if len(face_lines) == 0:
        return np.empty(0, dtype=np.int64)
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
        return corner_tokens.astype(np.int64)
    except ValueError:
        raise ObjError(f"{name} has a face corner that is not a vertex index") from None
    except OverflowError:
        raise ObjError(f"{name} has a face that uses a vertex that does not exist") from None


def _resolve_corners(indices, sizes, face_lines, vertex_lines, vertex_count, name):
    """0-based vertex indices of the face corners; raises for one that names no vertex.

    `indices` (k,) int64 as written (1-based, or negative) is overwritten.
    """
    negative = np.flatnonzero(indices < 0)
    zero = indices == 0
    indices -= 1
    if len(negative):
        # Negative indices count back from the last vertex defined before the face.
        face = np.searchsorted(np.cumsum(sizes), negative, side="right")
        indices[negative] += 1 + np.searchsorted(vertex_lines, face_lines[face])
    bad = zero | (indices < 0) | (indices >= vertex_count)
    if bad.any():
        face = np.searchsorted(np.cumsum(sizes), np.flatnonzero(bad)[0], side="right")
        line = int(face_lines[face]) + 1
        raise ObjError(f"{name} line {line}: a face uses a vertex that does not exist")
    return indices


def obj_with_positions(obj, positions):
    """The bytes of `obj`'s file with its vertex coordinates replaced by `positions` (n, 3).

    Everything else is kept, except vertex normals (``vn`` lines and the normal
    part of face corners), which would describe the undeformed surface. The
    file is rewritten block by block, so that only one block's lines exist as
    Python objects at a time.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != obj.vertices.shape:
        raise ValueError(
            f"positions have shape {positions.shape}, the OBJ has {obj.vertices.shape}"
        )
    # Vertices that did not move keep their original text, so a diff shows only the edit.
    moved = np.flatnonzero((positions != obj.vertices).any(axis=1))
    moved_lines = obj.vertex_lines[moved]
    tails = obj.vertex_line_tails
    pieces = [obj.prefix]
    first_line = 0
    for start, end in _blocks(obj.text, len(obj.prefix)):
        block = obj.text[start:end]
        lines = np.array(block.split(b"\n"), dtype=object)
        # A block ends with "\n", so split() gives one empty last element (none for a
        # last line without one): the block's own lines are the others.
        line_count = len(lines) - 1 if block.endswith(b"\n") else len(lines)
        last_line = first_line + line_count
        here = slice(*np.searchsorted(moved_lines, [first_line, last_line]))
        if here.start < here.stop:
            chosen = moved[here]
            fields = np.empty((len(chosen), 4), dtype=object)
            # Python floats, whose repr is the shortest text that reads back to the same double.
            fields[:, :3] = positions[chosen].astype(object)
            fields[:, 3] = [tails[vertex] for vertex in chosen.tolist()]
            formatted = (b"v %a %a %a%b\n" * len(chosen)) % tuple(fields.ravel())
            lines[moved_lines[here] - first_line] = formatted.split(b"\n")[:-1]
        if len(obj.normal_lines):
            lines = _without_normals(lines, obj, first_line, last_line)
        pieces.append(b"\n".join(lines.tolist()))
        first_line = last_line
    return b"".join(pieces)


def _without_normals(lines, obj, first_line, last_line):
    """A block's `lines` without ``vn`` lines and with the normal part of its face corners."""
    faces = obj.face_lines[np.searchsorted(obj.face_lines, first_line) :]
    faces = faces[faces < last_line] - first_line
    if len(faces):
        text = b"\n".join(lines[faces])
        text = re.sub(rb"(\S)/(-?\d*)/-?\d+", rb"\1/\2", text)  # v/vt/vn → v/vt, v//vn → v/
        text = re.sub(rb"/(?=\s|$)", b"", text)  # v/ → v
        lines[faces] = text.split(b"\n")
    normals = obj.normal_lines[np.searchsorted(obj.normal_lines, first_line) :]
    normals = normals[normals < last_line] - first_line
    keep = np.ones(len(lines), dtype=bool)
    keep[normals] = False
    return lines[keep]
