"""Handle motions: rotations are rigid and turn about the given centre; steps compose in order."""

import numpy as np
import pytest

from laplace_addon.io import transforms


@pytest.mark.parametrize("axis", ["x", "y", "Z", "1,2,3"])
def test_rotation_is_a_proper_rotation_about_the_axis(axis):
    unit = transforms.axis_vector(axis)
    rotation = transforms.rotation(unit, 37.0)
    np.testing.assert_allclose(rotation @ rotation.T, np.identity(3), atol=1e-15)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation @ unit, unit, atol=1e-15)


def test_right_handed_quarter_turn_about_z():
    rotation = transforms.rotation(transforms.axis_vector("z"), 90)
    np.testing.assert_allclose(rotation @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_about_keeps_the_centre_fixed():
    center = np.array([1.0, -2.0, 3.0])
    matrix = transforms.about(transforms.rotation(transforms.axis_vector("x"), 50), center)
    np.testing.assert_allclose(
        transforms.apply_affine(matrix, center[None]), center[None], atol=1e-14
    )
    scaled = transforms.about(2 * np.identity(3), center)
    np.testing.assert_allclose(
        transforms.apply_affine(scaled, [[2.0, -2.0, 3.0]]), [[3.0, -2.0, 3.0]]
    )


def test_translation_and_application():
    points = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(
        transforms.apply_affine(transforms.translation([1, 2, 3]), points),
        points + np.array([1, 2, 3]),
    )


@pytest.mark.parametrize("axis", ["w", "1,2", "0,0,0", "a,b,c", "nan,0,1"])
def test_bad_axis(axis):
    with pytest.raises(ValueError, match="axis"):
        transforms.axis_vector(axis)
