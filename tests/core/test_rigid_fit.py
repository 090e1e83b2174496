"""rigid_fit: the least-squares rigid motion between corresponding point sets."""

import numpy as np
import pytest

from laplace_addon.core.rigid_fit import rigid_fit
from tests.meshes import rotation


def test_recovers_a_rigid_motion_exactly():
    points = np.random.default_rng(1).standard_normal((20, 3))
    motion = np.eye(4)
    motion[:3, :3] = rotation([0.3, -1.1, 2.0], 130.0)
    motion[:3, 3] = [1.0, -2.0, 0.5]
    moved = points @ motion[:3, :3].T + motion[:3, 3]
    np.testing.assert_allclose(rigid_fit(points, moved), motion, atol=1e-12)


def test_a_mirror_image_gets_a_rotation_never_a_reflection():
    points = np.random.default_rng(2).standard_normal((20, 3))
    fit = rigid_fit(points, points * [-1.0, 1.0, 1.0])
    assert np.linalg.det(fit[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(fit[:3, :3] @ fit[:3, :3].T, np.eye(3), atol=1e-12)


def test_noisy_points_fit_no_worse_than_the_motion_that_made_them():
    rng = np.random.default_rng(3)
    points = rng.standard_normal((50, 3))
    turn = rotation([1.0, 1.0, 0.0], 40.0)
    noisy = points @ turn.T + [0.0, 2.0, 0.0] + 0.01 * rng.standard_normal((50, 3))

    def misfit(motion_rotation, translation):
        return np.linalg.norm(points @ motion_rotation.T + translation - noisy)

    fit = rigid_fit(points, noisy)
    assert misfit(fit[:3, :3], fit[:3, 3]) <= misfit(turn, np.array([0.0, 2.0, 0.0]))


def test_no_points_give_the_identity_and_one_point_a_translation():
    np.testing.assert_array_equal(rigid_fit(np.empty((0, 3)), np.empty((0, 3))), np.eye(4))
    fit = rigid_fit([[1.0, 2.0, 3.0]], [[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(fit[:3, :3] @ [1.0, 2.0, 3.0] + fit[:3, 3], [0.0, 0.0, 1.0])
