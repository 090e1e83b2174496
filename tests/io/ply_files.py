"""PLY files written by the tests themselves, in every format and with awkward layouts."""

import numpy as np

_CODES = {"uchar": "u1", "short": "i2", "int": "i4", "float": "f4", "double": "f8"}
_ORDERS = {"binary_little_endian": "<", "binary_big_endian": ">"}


def ply_bytes(
    vertices, faces, file_format="ascii", vertex_properties=None, before=0, before_lists=False
):
    """A PLY of `vertices` (n, 3) and triangles `faces` (m, 3).

    vertex_properties : [(type, name)], x, y and z among them; the others hold
        made-up values (default: float x, y, z only)
    before : records of an element "marker" (one uchar, one float; with
        `before_lists` a list of two ints instead) written before the vertices
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    properties = vertex_properties or [("float", "x"), ("float", "y"), ("float", "z")]
    count = len(vertices)
    columns = {
        name: vertices[:, "xyz".index(name)] if name in ("x", "y", "z") else np.arange(count) % 7
        for _, name in properties
    }
    header = ["ply", f"format {file_format} 1.0", "comment written by the tests"]
    if before:
        header += [f"element marker {before}"]
        header += (
            ["property list uchar int members"]
            if before_lists
            else ["property uchar tag", "property float size"]
        )
    header += [f"element vertex {count}"]
    header += [f"property {kind} {name}" for kind, name in properties]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    text = ("\n".join(header) + "\nend_header\n").encode()
    markers = np.arange(before)
    if file_format == "ascii":
        lines = [f"2 {m} {m + 1}" if before_lists else f"{m % 200} {m * 0.5}" for m in markers]
        lines += [" ".join(repr(columns[name][i].item()) for _, name in properties)
                  for i in range(count)]  # fmt: skip
        lines += ["3 " + " ".join(map(str, face)) for face in faces]
        return text + ("\n".join(lines) + "\n").encode()
    order = _ORDERS[file_format]
    if before_lists:
        marker = np.zeros(before, dtype=[("n", "u1"), ("members", order + "i4", 2)])
        marker["n"], marker["members"] = 2, markers[:, None] + [0, 1]
    else:
        marker = np.zeros(before, dtype=[("tag", "u1"), ("size", order + "f4")])
        marker["tag"], marker["size"] = markers % 200, markers * 0.5
    record = np.zeros(count, dtype=[(name, order + _CODES[kind]) for kind, name in properties])
    for _, name in properties:
        record[name] = columns[name]
    face = np.zeros(len(faces), dtype=[("n", "u1"), ("v", order + "i4", 3)])
    face["n"], face["v"] = 3, faces
    return text + marker.tobytes() + record.tobytes() + face.tobytes()
