"""The rigid motion that best maps one point set onto another.

    (R, t) = argmin_{R ∈ SO(3), t} Σ_i ‖R s_i + t − d_i‖²

[Kabsch 1976; Umeyama 1991]: with the centroids s̄, d̄ and the cross-covariance
A = Σ_i (d_i − d̄)(s_i − s̄)ᵀ, R is A's closest rotation, tr(Rᵀ A) maximal (its SVD
with the reflection turned into a rotation: rotations.exact_closest_rotations),
and t = d̄ − R s̄. The extension uses it to give a handle added to a posed mesh
the reference pose that holds its vertices where they are shown.

Inputs: ``source``, ``target`` (k, 3) float64, corresponding points. Output:
the (4, 4) float64 homogeneous matrix of x ↦ R x + t.
"""

import numpy as np

from .rotations import exact_closest_rotations


def rigid_fit(source, target):
    """The least-squares rigid motion from `source` onto `target`; see the module docstring.

    Parameters
    ----------
    source, target : (k, 3) float64, point i of `source` corresponding to point i of `target`

    Returns
    -------
    (4, 4) float64, the identity for k = 0. With fewer than three points in
    general position the rotation is one of the minimizers.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    motion = np.eye(4)
    if len(source) == 0:
        return motion
    source_centre, target_centre = source.mean(axis=0), target.mean(axis=0)
    covariance = (target - target_centre).T @ (source - source_centre)
    motion[:3, :3] = exact_closest_rotations(covariance[None])[0]
    motion[:3, 3] = target_centre - motion[:3, :3] @ source_centre
    return motion
