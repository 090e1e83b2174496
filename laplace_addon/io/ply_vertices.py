"""PLY vertex positions read with numpy, to see what Blender's importer hides.

Blender's PLY importer reads a ``nan`` or ``inf`` coordinate as 0, so a broken
scan would be deformed as if it were whole; the command line reads the
coordinates itself to refuse such a file. ``read_ply_positions`` parses the
header (format, elements and their properties) and returns the x, y, z columns
of the ``vertex`` element:

- ASCII: the vertex element's lines, located by counting newlines (one line per
  record of the elements before it), split into one array of numbers;
- binary, either byte order: one structured array over the file's bytes
  (``np.frombuffer``) with the header's types, after the fixed-size records of
  the elements before it.

No loop over vertices or faces. Layouts whose vertex records cannot be located
without walking records one by one raise ``PlyError``: list properties in the
vertex element, or a binary element with list properties before it (writers put
the vertices first).
"""

from pathlib import Path

import numpy as np

# PLY's type names, old and new, as numpy type codes (the byte order is added per file).
PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_BYTE_ORDERS = {"binary_little_endian": "<", "binary_big_endian": ">"}


class PlyError(ValueError):
    """The file is not a PLY whose vertices this reader can locate; the message says why."""


def read_ply_positions(path):
    """The (n, 3) float64 x, y, z of every vertex of the PLY file `path`, in file order.

    Values are as written: NaN and infinity are kept (the caller decides).

    Raises
    ------
    PlyError when the header is malformed, has no vertex element with x, y and
    z, the vertex data are cut short or not numbers, or the layout is one of
    those the module docstring lists.
    """
    data = Path(path).read_bytes()
    name = str(path)
    file_format, elements, body = _header(data, name)
    before = []
    for element_name, count, properties in elements:
        if element_name == "vertex":
            break
        before.append((count, properties))
    else:
        raise PlyError(f"{name}: the PLY has no vertex element")
    if any(kind == "list" for kind, _, _ in properties):
        raise PlyError(f"{name}: the PLY's vertex element has a list property, which is not read")
    names = [property_name for _, _, property_name in properties]
    missing = [axis for axis in "xyz" if axis not in names]
    if missing:
        raise PlyError(f"{name}: the PLY's vertices have no {', '.join(missing)} property")
    columns = [names.index(axis) for axis in "xyz"]
    if file_format == "ascii":
        records = _ascii_records(data, body, sum(c for c, _ in before), count, len(names), name)
        return records[:, columns]
    order = _BYTE_ORDERS[file_format]
    offset = body
    for other_count, other_properties in before:
        if any(kind == "list" for kind, _, _ in other_properties):
            raise PlyError(
                f"{name}: an element with list properties comes before the PLY's vertices, "
                "which is not read (write the vertices first)"
            )
        offset += other_count * sum(
            np.dtype(order + code).itemsize for _, code, _ in other_properties
        )
    record = np.dtype([(f"p{i}", order + code) for i, (_, code, _) in enumerate(properties)])
    if len(data) < offset + count * record.itemsize:
        raise PlyError(f"{name}: the PLY ends inside its vertex data")
    records = np.frombuffer(data, dtype=record, count=count, offset=offset)
    return np.stack([records[f"p{column}"].astype(np.float64) for column in columns], axis=1)


def _header(data, name):
    """(format, [(element, count, [(kind, numpy code, property)]), …], body offset) of a PLY."""
    end = data.find(b"end_header")
    newline = data.find(b"\n", end)
    if not data.startswith(b"ply") or end < 0 or newline < 0:
        raise PlyError(f"{name}: not a PLY file (no 'ply' … 'end_header' header)")
    file_format, elements = None, []
    for number, line in enumerate(data[:end].decode("ascii", "replace").splitlines(), start=1):
        words = line.split()
        try:
            if words[:1] == ["format"]:
                file_format = words[1]
            elif words[:1] == ["element"]:
                elements.append((words[1], int(words[2]), []))
            elif words[:2] == ["property", "list"]:
                elements[-1][2].append(("list", PLY_TYPES[words[3]], words[4]))
            elif words[:1] == ["property"]:
                elements[-1][2].append(("scalar", PLY_TYPES[words[1]], words[2]))
        except (IndexError, KeyError, ValueError):
            raise PlyError(f"{name}: PLY header line {number} is malformed: {line!r}") from None
    if file_format not in ("ascii", *_BYTE_ORDERS):
        raise PlyError(f"{name}: unknown PLY format {file_format!r}")
    if any(count < 0 for _, count, _ in elements):
        raise PlyError(f"{name}: a PLY element has a negative count")
    return file_format, elements, newline + 1


def _ascii_records(data, body, skip, count, width, name):
    """(count, width) float64 of the `count` lines after the first `skip` lines from `body`."""
    if count == 0:
        return np.empty((0, width))
    newlines = body + np.flatnonzero(np.frombuffer(data, dtype=np.uint8, offset=body) == 10)
    # The last line may lack its newline; any line before it may not.
    if count and len(newlines) < skip + count - 1:
        raise PlyError(f"{name}: the PLY ends inside its vertex data")
    start = body if skip == 0 else int(newlines[skip - 1]) + 1
    end = int(newlines[skip + count - 1]) + 1 if len(newlines) >= skip + count else len(data)
    tokens = data[start:end].split()
    if len(tokens) != count * width:
        raise PlyError(f"{name}: the PLY's vertex lines do not hold {width} values each")
    try:
        return np.array(tokens, dtype=bytes).astype(np.float64).reshape(count, width)
    except ValueError:
        raise PlyError(f"{name}: a PLY vertex value is not a number") from None
