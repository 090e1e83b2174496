"""Meshes shared by the engine's tests."""

import pytest

from tests.meshes import tube


@pytest.fixture(scope="module")
def small_tube():
    """A 160-vertex tube: vertices, faces, the bottom ring (anchors), the top ring (handles)."""
    vertices, faces, index = tube(rings=16, segments=10, height=5.0)
    return vertices, faces, index[0], index[-1]
