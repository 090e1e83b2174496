"""Every method and backend is translation and scale equivariant, and finite.

For a mesh M, a scale s and an offset o, deforming s M + o towards s T + o must
give s R + o, R the result for M and T: where a mesh sits (a scan in UTM
coordinates at 1e7) and its units (1e-6 to 1e6, and 1e-90 or 1e160 where
Heron's area under- or overflows) may not change the shape. The tolerance is
1e-9 of the mesh's size plus the rounding the offset alone puts into the
input, 16 ε |o| / s.
"""

import numpy as np
import pytest

from laplace_addon.core import LaplacianDeformer, cholmod_available
from tests.meshes import rotation, tube

BACKENDS = ["superlu"] + (["cholmod"] if cholmod_available() else [])
SOLVERS = [
    {"method": "naive"},
    {"method": "lse", "lse_solver": "direct"},
    {"method": "lse", "lse_solver": "iterative"},
    {"method": "arap"},
    {"method": "arap", "constraints": "soft"},
    {"method": "lse", "constraints": "soft"},
]
# A numpy warning is an overflow or invalid operation somewhere on the way.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")
FRAMES = [
    (1e-6, 0.0),
    (1e-6, 1.0),
    (1e-3, -1e3),
    (1.0, 1e7),
    (1e3, 1e7),
    (1e6, -1e7),
    (1e-90, 0.0),
    (1e160, 1e160),
]


def random_tube(seed):
    """A jittered 96-vertex tube of height 3: anchors at the bottom, handles on top, targets."""
    generator = np.random.default_rng(seed)
    vertices, faces, index = tube(rings=8, segments=12, height=3.0)
    vertices = vertices + generator.normal(scale=0.03, size=vertices.shape)
    handles = index[-1]
    turn = rotation(generator.normal(size=3), generator.uniform(20, 120))
    center = vertices[handles].mean(axis=0)
    targets = (vertices[handles] - center) @ turn.T + center + generator.normal(size=3)
    return vertices, faces, index[0], handles, targets


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("options", SOLVERS, ids=lambda o: "-".join(o.values()))
def test_results_are_translation_and_scale_equivariant_and_finite(options, backend):
    for seed, (scale, offset) in enumerate(FRAMES):
        vertices, faces, anchors, handles, targets = random_tube(seed)
        options = {**options, "backend": backend}
        unit = LaplacianDeformer(vertices, faces, anchors, handles, **options).deform(targets)
        placed = LaplacianDeformer(
            vertices * scale + offset, faces, anchors, handles, **options
        ).deform(targets * scale + offset)
        assert np.isfinite(placed).all(), (scale, offset)
        size = np.ptp(vertices, axis=0).max()
        tolerance = 1e-9 * size + 16 * np.finfo(float).eps * abs(offset) / scale
        error = np.abs((placed - offset) / scale - unit).max()
        assert error <= tolerance, (scale, offset, error)


@pytest.mark.parametrize("method", ["naive", "lse"])
def test_affine_responses_are_equivariant(method):
    vertices, faces, anchors, handles, _ = random_tube(3)
    transform = np.eye(4)
    transform[:3, :3] = rotation([1, 2, 3], 70.0)
    transform[:3, 3] = [0.5, -1.0, 2.0]
    groups = np.zeros(len(handles), dtype=np.int64)
    scale, offset = 1e4, 1e7
    # The same motion in the placed frame: x ↦ s M ((x − o) / s) + o.
    placed_transform = transform.copy()
    shift = scale * transform[:3, 3] + offset - transform[:3, :3] @ np.full(3, offset)
    placed_transform[:3, 3] = shift
    unit = LaplacianDeformer(
        vertices, faces, anchors, handles, method=method, affine_groups=groups
    ).deform_affine(transform[None])
    placed = LaplacianDeformer(
        vertices * scale + offset, faces, anchors, handles, method=method, affine_groups=groups
    ).deform_affine(placed_transform[None])
    tolerance = 1e-9 * 3.0 + 64 * np.finfo(float).eps * offset / scale
    assert np.abs((placed - offset) / scale - unit).max() <= tolerance


@pytest.mark.parametrize("offset", [1e4, 1e7])
def test_arap_stops_alike_and_reports_the_same_energy_wherever_the_mesh_sits(offset):
    # At 1e7 the energy, a difference of O(offset²) terms, was rounding: ARAP
    # stopped after 2 iterations at 7 times the energy, 0.44 off on a height of 4.
    vertices, faces, anchors, handles, targets = random_tube(11)
    here = LaplacianDeformer(vertices, faces, anchors, handles)
    there = LaplacianDeformer(vertices + offset, faces, anchors, handles)
    unit = here.deform(targets)
    placed = there.deform(targets + offset)
    assert there.stats.iterations == here.stats.iterations
    assert abs(there.stats.energy - here.stats.energy) <= 1e-6 * here.stats.energy
    assert np.abs(placed - offset - unit).max() <= 1e-9 * 3.0 + 16 * np.finfo(float).eps * offset
