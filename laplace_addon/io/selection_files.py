"""Per-vertex selection and handle-motion files, parsed with numpy (no ``bpy``).

- ``.sel`` [Botsch and Sorkine 2008]: ``#`` comment lines, then one integer per
  vertex: ``0`` fixed, ``1`` free (region of interest), ``2`` handle. The region
  of interest is {1, 2}, the anchors {0}, the handle {2}.
- ``.def``: ``#`` comment lines, then a 4 × 4 row-major affine matrix M applied
  to the handle's rest positions as homogeneous columns, p' = M · [p, 1].
- index files: one 0-based vertex index per line; ``#`` comments and blank
  lines are ignored.

Each reader raises :class:`SelectionError` (a ``ValueError``) whose message
names the file and what is wrong with it.
"""

import dataclasses
import os

import numpy as np


class SelectionError(ValueError):
    """A selection or motion file that cannot be used; the message says why."""


@dataclasses.dataclass
class BotschSorkineSelection:
    """Vertex roles from a ``.sel`` file (sorted int64 index arrays)."""

    anchors: np.ndarray
    region: np.ndarray
    handle: np.ndarray


def _numbers(path, dtype, what):
    """The whitespace-separated numbers of `path` after ``#`` comments, as a 1-D array."""
    try:
        with open(path, "rb") as handle:
            text = handle.read()
    except OSError as error:
        raise SelectionError(f"cannot read {what} {path}: {error.strerror}") from None
    tokens = _without_comments(text).split()
    try:
        values = np.array(tokens, dtype=np.bytes_).astype(dtype) if tokens else np.empty(0, dtype)
    except ValueError:
        raise SelectionError(f"{what} {path} holds something that is not a number") from None
    return values


def _without_comments(text):
    """`text` with every ``#`` … end-of-line removed, vectorized over its bytes."""
    data = np.frombuffer(text, dtype=np.uint8)
    if not (data == ord("#")).any():
        return text
    newline = data == ord("\n")
    line = np.cumsum(newline) - newline
    hash_position = np.flatnonzero(data == ord("#"))
    # First "#" of each line that has one; every byte of that line from there on is a comment.
    first_hash = np.full(int(line[-1]) + 1, len(data), dtype=np.int64)
    np.minimum.at(first_hash, line[hash_position], hash_position)
    keep = (np.arange(len(data)) < first_hash[line]) | newline
    return data[keep].tobytes()


def read_sel(path, vertex_count):
    """Anchors, region of interest and handle of a Botsch–Sorkine ``.sel`` file.

    Parameters
    ----------
    path : the ``.sel`` file
    vertex_count : int, the mesh's vertex count; the file must list exactly one
        label per vertex

    Returns
    -------
    BotschSorkineSelection
    """
    labels = _numbers(path, np.float64, "selection")
    name = os.fspath(path)
    if len(labels) != vertex_count:
        raise SelectionError(
            f"selection {name} has {len(labels)} labels for a mesh of {vertex_count} vertices"
        )
    invalid = ~np.isin(labels, (0, 1, 2))
    if invalid.any():
        first = int(np.flatnonzero(invalid)[0])
        raise SelectionError(
            f"selection {name}: label {labels[first]:g} at vertex {first} is not 0, 1 or 2"
        )
    handle = np.flatnonzero(labels == 2)
    if len(handle) == 0:
        raise SelectionError(f"selection {name} has no handle vertex (label 2)")
    return BotschSorkineSelection(
        anchors=np.flatnonzero(labels == 0),
        region=np.flatnonzero(labels >= 1),
        handle=handle,
    )


def read_def(path):
    """The (4, 4) float64 affine matrix of a ``.def`` file (row-major, last row 0 0 0 1)."""
    values = _numbers(path, np.float64, "motion file")
    name = os.fspath(path)
    if len(values) != 16:
        raise SelectionError(f"motion file {name} has {len(values)} numbers, expected 16 (4 × 4)")
    if not np.isfinite(values).all():
        raise SelectionError(f"motion file {name} contains NaN or infinity")
    matrix = values.reshape(4, 4)
    if not np.allclose(matrix[3], (0, 0, 0, 1), atol=1e-9):
        raise SelectionError(f"motion file {name}: the last row must be 0 0 0 1 (an affine map)")
    return matrix


def read_indices(path, vertex_count, what="index file"):
    """The sorted, distinct int64 vertex indices listed in `path`, one per line.

    Raises when the file is empty, holds anything but an integer written as
    one (``1e20`` and ``3.0`` are refused, not cast), or names a vertex outside
    ``0 … vertex_count − 1``.
    """
    name = os.fspath(path)
    try:
        indices = _numbers(path, np.int64, what)
    except SelectionError:
        raise SelectionError(f"{what} {name} holds something that is not a whole number") from None
    except OverflowError:
        raise SelectionError(
            f"{what} {name} names a vertex beyond any mesh (the mesh has {vertex_count} "
            f"vertices, 0 … {vertex_count - 1})"
        ) from None
    if len(indices) == 0:
        raise SelectionError(f"{what} {name} lists no vertex")
    outside = (indices < 0) | (indices >= vertex_count)
    if outside.any():
        raise SelectionError(
            f"{what} {name}: vertex {int(indices[outside][0])} does not exist "
            f"(the mesh has {vertex_count} vertices, 0 … {vertex_count - 1})"
        )
    return np.unique(indices)
