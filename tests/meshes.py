"""Meshes for tests: generated ones, and readers for the third-party ones in ../shared/meshes."""

import pathlib

import numpy as np
import pytest

SHARED_MESHES = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def obj_bytes(vertices, faces):
    """OBJ text for (V, F), 1-based, with 17 significant digits so it reads back exactly."""
    text = (("v %.17g %.17g %.17g\n" * len(vertices)) % tuple(np.ravel(vertices))).encode()
    corners = np.asarray(faces) + 1
    text += (
        ("f" + " %d" * corners.shape[1] + "\n") * len(corners) % tuple(corners.ravel())
    ).encode()
    return text


def shared_mesh_path(name):
    """Path of a file in ../shared/meshes; skips the test with a reason when it is absent."""
    path = SHARED_MESHES / name
    if not path.exists():
        pytest.skip(f"third-party mesh {name} not found in {SHARED_MESHES} (../shared is absent)")
    return path


def read_shared_mesh(name):
    """(V, F) of a third-party mesh, read with libigl (the test oracle)."""
    import igl

    vertices, faces = igl.read_triangle_mesh(str(shared_mesh_path(name)))
    return np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)


def read_botsch_case(name):
    """A Botsch–Sorkine 2008 benchmark case: V, F, per-vertex labels, 4×4 handle matrix."""
    vertices, faces = read_shared_mesh(f"botsch08_{name}.off")
    labels = np.loadtxt(shared_mesh_path(f"botsch08_{name}.sel"), comments="#").astype(np.int64)
    matrix = np.loadtxt(shared_mesh_path(f"botsch08_{name}.def"), comments="#")
    return vertices, faces, labels, matrix


def grid(rows=8, cols=8, size=1.0, bump=0.0):
    """A (rows × cols)-vertex square grid in the xy plane, optionally bumped in z."""
    x, y = np.meshgrid(np.linspace(0, size, cols), np.linspace(0, size, rows))
    z = bump * np.sin(3 * np.pi * x / size) * np.sin(3 * np.pi * y / size)
    vertices = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    index = np.arange(rows * cols).reshape(rows, cols)
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return vertices, faces


def tube(rings=30, segments=16, radius=1.0, height=10.0):
    """An open cylinder along z; returns V, F and the (rings, segments) index of each vertex."""
    angle = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    theta, z = np.meshgrid(angle, np.linspace(0, height, rings))
    vertices = np.stack(
        [radius * np.cos(theta).ravel(), radius * np.sin(theta).ravel(), z.ravel()], axis=1
    )
    index = np.arange(rings * segments).reshape(rings, segments)
    a, b = index[:-1], np.roll(index[:-1], -1, axis=1)
    c, d = index[1:], np.roll(index[1:], -1, axis=1)
    faces = np.concatenate(
        [
            np.stack([a.ravel(), b.ravel(), d.ravel()], 1),
            np.stack([a.ravel(), d.ravel(), c.ravel()], 1),
        ]
    )
    return vertices, faces, index


def icosphere(subdivisions=2):
    """A unit icosphere (closed, genus 0) by midpoint subdivision."""
    t = (1 + 5**0.5) / 2
    vertices = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
        dtype=np.float64,
    )  # fmt: skip
    faces = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    )  # fmt: skip
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        midpoints = len(vertices) + inverse.reshape(3, -1).T
        vertices = np.concatenate([vertices, vertices[unique].mean(axis=1)])
        a, b, c = faces.T
        ab, bc, ca = midpoints.T
        faces = np.concatenate(
            [np.stack(x, 1) for x in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])]
        )
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    return vertices, faces


def rotation(axis, degrees):
    """The 3×3 rotation about `axis` by `degrees` (Rodrigues)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    angle = np.radians(degrees)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def diagonal(vertices):
    """Bounding-box diagonal length."""
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def twisted_targets(vertices, handles, degrees=45.0, shift=(0.3, 0.0, 0.5)):
    """The handles turned about z around their centroid by `degrees`, then shifted."""
    center = vertices[handles].mean(axis=0)
    return (vertices[handles] - center) @ rotation([0, 0, 1], degrees).T + center + shift
