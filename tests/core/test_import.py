"""The engine never imports bpy."""

import textwrap

from tests.subprocesses import run_python


def test_core_imports_and_runs_where_bpy_cannot_be_imported(tmp_path):
    script = textwrap.dedent(
        """
        import sys
        sys.modules["bpy"] = None  # any `import bpy` now raises ImportError
        import numpy as np
        from laplace_addon.core import LaplacianDeformer
        vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
        faces = np.array([[0, 1, 2], [1, 3, 2]])
        moved = LaplacianDeformer(vertices, faces, [0], [3], method="naive").deform([[1, 1, 1]])
        assert abs(moved[3] - 1).max() < 1e-12
        assert not any(name == "bpy" or name.startswith("bpy.") for name in sys.modules
                       if sys.modules[name] is not None)
        print("ok")
        """
    )
    result = run_python("-c", script, cwd=".", path=None)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
