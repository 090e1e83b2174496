"""L-BFGS from a factored initial inverse: the secant condition, and its two loops in pieces."""

import numpy as np

from laplace_addon.core import lbfgs as lbfgs_module
from laplace_addon.core.lbfgs import Lbfgs
from laplace_addon.core.pieces import finished


def spd_solve(rng, size):
    system = rng.standard_normal((size, size))
    system = system @ system.T + size * np.eye(size)
    return lambda vector: np.linalg.solve(system, vector.reshape(size)).reshape(vector.shape)


def filled(memory, pairs, rng, solve):
    lbfgs = Lbfgs(memory, solve)
    for _ in range(pairs):
        step = rng.standard_normal((4, 3))
        lbfgs.update(step, step + 0.1 * rng.standard_normal((4, 3)))
    return lbfgs


def test_the_inverse_hessian_satisfies_the_secant_condition_of_its_newest_pair():
    rng = np.random.default_rng(4)
    solve = spd_solve(rng, 12)
    lbfgs = filled(5, 9, rng, solve)
    step, change, _ = lbfgs.pairs[-1]
    # H_k y_k = s_k: BFGS's defining property, whatever the initial inverse.
    np.testing.assert_allclose(finished(lbfgs.product_pieces(change)), step, atol=1e-12)
    assert len(lbfgs.pairs) == 5
    # Without pairs it is the initial inverse, and the direction is −H g.
    vector = rng.standard_normal((4, 3))
    np.testing.assert_array_equal(finished(Lbfgs(5, solve).product_pieces(vector)), solve(vector))
    np.testing.assert_array_equal(lbfgs.direction(vector), -finished(lbfgs.product_pieces(vector)))


def test_the_direction_comes_with_its_image_under_a_linear_map():
    # A s kept with each pair and A H_0 given: A d with no product with A.
    rng = np.random.default_rng(7)
    mapping = rng.standard_normal((12, 12))

    def image(vector):
        return (mapping @ vector.reshape(12)).reshape(vector.shape)

    solve = spd_solve(rng, 12)
    lbfgs = Lbfgs(5, solve, lambda vector: image(solve(vector)))
    for _ in range(8):
        step = rng.standard_normal((4, 3))
        lbfgs.update(step, step + 0.1 * rng.standard_normal((4, 3)), image(step))
    assert len(lbfgs.pairs) == len(lbfgs.images) == 5
    gradient = rng.standard_normal((4, 3))
    direction, direction_image = lbfgs.direction_and_image(gradient)
    np.testing.assert_allclose(direction, lbfgs.direction(gradient), atol=1e-14)
    np.testing.assert_allclose(direction_image, image(direction), atol=1e-12)


def test_pairs_without_positive_curvature_are_skipped():
    rng = np.random.default_rng(5)
    lbfgs = Lbfgs(5, spd_solve(rng, 12))
    step = rng.standard_normal((4, 3))
    lbfgs.update(step, -step)
    assert lbfgs.pairs == []


def test_the_two_loops_run_in_pieces_of_pairs_around_the_back_substitution(monkeypatch):
    monkeypatch.setattr(lbfgs_module, "PAIRS_PER_PIECE", 3)
    rng = np.random.default_rng(6)
    lbfgs = filled(40, 10, rng, spd_solve(rng, 12))
    pieces = lbfgs.product_pieces(rng.standard_normal((4, 3)))
    names = []
    while True:
        try:
            names.append(next(pieces))
        except StopIteration:
            break
    count = len(lbfgs.pairs)
    assert count >= 7
    loop = ["pairs"] * -(-count // 3)
    assert names == [*loop, "back-substitution", *loop]
