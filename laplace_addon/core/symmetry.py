"""Mirror symmetry about a coordinate plane: the vertex map, mirrored handles, symmetrizing.

A mesh is symmetric about the plane x_a = 0 (a = 0, 1, 2 for X, Y, Z;
Blender's mirror convention is X in the object's local space) when the
reflection S = I − 2 e_a e_aᵀ maps its vertex set onto itself:

    mirror[i] = argmin_j ‖S v_i − v_j‖,   found by a k-d tree,

accepted when every match lies within `tolerance` and the map is an
involution (mirror[mirror[i]] = i; vertices on the plane map to themselves).

A handle moved by the affine map M then has a mirror image: its mirrored
vertices moved by S M S, which is what a symmetric edit asks of them. With
symmetric constraints on a symmetric mesh, the energies of ``naive`` and
``lse`` (convex, with a unique minimizer) have a symmetric solution, and
ARAP's iteration keeps a symmetric start symmetric; ``symmetrized`` removes
what rounding leaves, ½ (V + S V[mirror]).

That holds when the discrete operators are symmetric too, which needs a
mirror-symmetric triangulation: a quad mesh triangulated face by face
(Blender's loop triangles) splits a quad and its mirror image along
diagonals that need not mirror each other, so its cotangent and uniform
Laplacians, and the solution, are only nearly symmetric. ``symmetrized_keeping``
then projects the solution onto mirror symmetry without touching the
constrained vertices: each free vertex is averaged with the mirror image of
its partner, or takes that image when the partner is constrained. With
constraints that are themselves symmetric (anchors mapped onto anchors, a
mirrored handle moved by S M S, on a rest shape symmetric to rounding) the
result is symmetric to rounding and the constraints stay exactly met.
"""

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

AXES = ("X", "Y", "Z")
# Matches are accepted within this fraction of the bounding-box diagonal:
# exported symmetric models agree to float32 rounding (~1e-7 relative), scans
# and sculpts mirrored by hand rarely to better than 1e-4.
DEFAULT_TOLERANCE = 1e-4


@dataclasses.dataclass(frozen=True)
class Mirror:
    """A vertex map of a mesh onto itself under the reflection across axis `axis`.

    indices : (n,) int64, mirror[i]
    axis : 0, 1 or 2
    largest_gap : float, the largest ‖S v_i − v_mirror[i]‖ found, in mesh units
    """

    indices: np.ndarray
    axis: int
    largest_gap: float

    @property
    def reflection(self):
        """S as a (4, 4) homogeneous matrix."""
        reflection = np.eye(4)
        reflection[self.axis, self.axis] = -1.0
        return reflection


def axis_index(axis):
    """0, 1 or 2 for "X", "Y", "Z" (or the index itself)."""
    if axis in AXES:
        return AXES.index(axis)
    if axis in (0, 1, 2):
        return int(axis)
    raise ValueError(f"unknown mirror axis {axis!r}: expected one of {', '.join(AXES)}")


def reflect(points, axis):
    """The points (k, 3) reflected across the plane x_axis = 0."""
    reflected = np.array(points, dtype=np.float64, copy=True)
    reflected[:, axis] *= -1.0
    return reflected


def find_mirror(vertices, axis="X", tolerance=DEFAULT_TOLERANCE):
    """Each vertex's mirror image among the vertices; see the module docstring.

    Parameters
    ----------
    vertices : (n, 3) float64
    axis : "X" | "Y" | "Z" (or 0, 1, 2), in the coordinates `vertices` are given in
    tolerance : float > 0, the largest accepted gap as a fraction of the diagonal

    Returns
    -------
    Mirror

    Raises
    ------
    ValueError naming the first vertex without a mirror image within the
    tolerance, or a pair of vertices claiming the same image.
    """
    axis = axis_index(axis)
    vertices = np.asarray(vertices, dtype=np.float64)
    diagonal = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))) or 1.0
    gaps, indices = cKDTree(vertices).query(reflect(vertices, axis))
    indices = indices.astype(np.int64)
    limit = tolerance * diagonal
    far = np.flatnonzero(gaps > limit)
    if len(far):
        first = int(far[0])
        raise ValueError(
            f"the mesh is not symmetric across {AXES[axis]}: {len(far)} vertices have no mirror "
            f"image within {tolerance:g} of the diagonal (first: vertex {first}, "
            f"{gaps[first] / diagonal:.2g} away)"
        )
    unpaired = np.flatnonzero(indices[indices] != np.arange(len(vertices)))
    if len(unpaired):
        first = int(unpaired[0])
        raise ValueError(
            f"the mirror across {AXES[axis]} is ambiguous: vertex {first} and vertex "
            f"{int(indices[indices[first]])} share the image {int(indices[first])} "
            "(duplicate vertices?)"
        )
    return Mirror(indices=indices, axis=axis, largest_gap=float(gaps.max(initial=0.0)))


def mirrored_handles(mirror, handles, groups):
    """The mirror images of handle vertices that no handle holds yet, and the group each mirrors.

    Parameters
    ----------
    mirror : Mirror
    handles : (h,) int64 handle vertex indices
    groups : (h,) int64, the affine group of each handle vertex

    Returns
    -------
    extra : (e,) int64, mirror images of handle vertices that are not handle vertices
        themselves (vertices on the plane, and handles already mirrored, add none)
    extra_groups : (e,) int64, the group of the handle vertex each one mirrors
    """
    handles = np.asarray(handles, dtype=np.int64)
    groups = np.asarray(groups, dtype=np.int64)
    images = mirror.indices[handles]
    fresh = ~np.isin(images, handles)
    return images[fresh], groups[fresh]


def mirrored_transforms(mirror, transforms):
    """S M S for each (k, 4, 4) affine map M: the motion a mirrored handle makes."""
    reflection = mirror.reflection
    return reflection @ np.asarray(transforms, dtype=np.float64) @ reflection


def symmetrized(mirror, positions):
    """½ (V + S V[mirror]): the nearest mirror-symmetric positions, (n, 3)."""
    positions = np.asarray(positions, dtype=np.float64)
    return 0.5 * (positions + reflect(positions[mirror.indices], mirror.axis))


def symmetrized_keeping(mirror, positions, kept):
    """The mirror-symmetric positions nearest `positions` that leave the `kept` vertices alone.

    Parameters
    ----------
    mirror : Mirror
    positions : (n, 3) float64
    kept : (n,) bool, the vertices whose positions stay (anchors, handles, outside the region)

    Returns
    -------
    (n, 3) float64: v_i where kept; S v_mirror[i] where only the partner is kept;
    ½ (v_i + S v_mirror[i]) otherwise
    """
    positions = np.asarray(positions, dtype=np.float64)
    kept = np.asarray(kept, dtype=bool)
    result = symmetrized(mirror, positions)
    follows = ~kept & kept[mirror.indices]
    result[follows] = reflect(positions[mirror.indices[follows]], mirror.axis)
    result[kept] = positions[kept]
    return result


def asymmetry(mirror, positions):
    """The largest ‖v_i − S v_mirror[i]‖: how far `positions` (n, 3) are from symmetric."""
    positions = np.asarray(positions, dtype=np.float64)
    gap = positions - reflect(positions[mirror.indices], mirror.axis)
    return float(np.sqrt((gap**2).sum(axis=1)).max(initial=0.0))
