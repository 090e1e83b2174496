"""Run by the packaging test in a clean interpreter: install the built zip, use it, report.

    BLENDER_USER_RESOURCES=<empty folder> python -I extension_probe.py ZIP [--exit-enabled]

Once bpy and numpy (which Blender provides) are loaded, the test environment's
site-packages leave ``sys.path``, so scipy, cholespy, cvxopt and ``laplace_addon`` can
only come from the installed extension. Prints one line ``RESULT {json}``.
With ``--exit-enabled`` it stops after the first deform and exits with the
add-on still enabled, as a script run in ``blender -b`` does. With
``--build-samples CHECKOUT OUT`` it then runs the checkout's
``samples/build_scenes.py`` by path, as ``blender -b --python`` does, for the
twist bar, and reports who bound it and whether the extension survived.
"""

import importlib
import json
import os
import sys

import bpy
import numpy as np
from mathutils import Matrix

# The test environment's site-packages: where numpy (and the bpy binary) were found.
_environment_site = os.path.dirname(os.path.dirname(os.path.abspath(np.__file__)))
sys.path[:] = [entry for entry in sys.path if os.path.abspath(entry) != _environment_site]

PACKAGE = "bl_ext.user_default.laplace_deform"


def make_strip():
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    obj = bpy.context.object
    obj.name = "Strip"
    obj.scale = (4.0, 1.0, 1.0)
    bpy.ops.object.transform_apply(scale=True)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.subdivide(number_cuts=8)
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def main():
    bundled = ("scipy", "cholespy", "cvxopt")
    report = {"preloaded": sorted(name for name in bundled if name in sys.modules)}
    bpy.ops.extensions.package_install_files(
        filepath=sys.argv[1], repo="user_default", enable_on_install=True
    )
    report["enabled"] = [addon.module for addon in bpy.context.preferences.addons]
    if PACKAGE not in report["enabled"]:
        print("RESULT " + json.dumps(report))
        return

    import cholespy
    import cvxopt
    import scipy

    # As the README's Scripting section says scripts import it.
    laplace_addon = importlib.import_module(PACKAGE + ".laplace_addon")
    mesh_io = importlib.import_module(PACKAGE + ".laplace_addon.blender.mesh_io")
    session = importlib.import_module(PACKAGE + ".laplace_addon.blender.session")

    report["scipy"], report["cholespy"] = scipy.__file__, cholespy.__file__
    report["cvxopt"] = cvxopt.__file__
    report["laplace_addon"] = laplace_addon.__file__

    obj = make_strip()
    x = mesh_io.read_positions(obj.data)[:, 0]
    mesh_io.set_vertex_group(obj, "fixed", np.flatnonzero(x < x.min() + 1e-6))
    tip = np.flatnonzero(x > x.max() - 1e-6)
    mesh_io.set_vertex_group(obj, "tip", tip)
    rest = mesh_io.read_positions(obj.data)
    fixed = np.flatnonzero(x < x.min() + 1e-6)
    # A naive bind as Bind makes it (the handle one affine group): auto's supernodal case.
    naive = laplace_addon.core.LaplacianDeformer(
        rest, mesh_io.loop_triangles(obj.data), fixed, tip, method="naive",
        affine_groups=np.zeros(len(tip), dtype=np.int64),
    )  # fmt: skip
    report["naive_bind_backend"] = naive.stats.backend

    info = laplace_addon.deform_object(obj, "fixed", {"tip": Matrix.Translation((0, 0, 1))})
    moved = mesh_io.read_positions(obj.data)
    report["api"] = {
        "backend": info["backend"],
        "max_residual": info["max_residual"],
        "tip_dz": float((moved[tip, 2] - rest[tip, 2]).mean()),
    }
    import addon_utils

    # Every module of the add-on is loaded now: the policy check sees them all.
    report["warnings"] = addon_utils._extensions_warnings_get()
    if "--exit-enabled" in sys.argv:
        print("RESULT " + json.dumps(report))
        return
    if "--build-samples" in sys.argv:
        checkout, out = sys.argv[sys.argv.index("--build-samples") + 1 :][:2]
        build_samples(report, checkout, out, session)
        print("RESULT " + json.dumps(report))
        return

    # The operators and the live handler of the installed add-on, with its preferences.
    bpy.context.preferences.addons[PACKAGE].preferences.backend = "superlu"
    bpy.ops.laplace.reset()
    empty = bpy.data.objects.new("Tip", None)
    bpy.context.scene.collection.objects.link(empty)
    empty.location = tuple(rest[tip].mean(axis=0))
    settings = obj.laplace_deform
    settings.anchor_group = "fixed"
    handle = settings.handles.add()
    handle.vertex_group = "tip"
    handle.empty = empty
    bpy.ops.laplace.bind()
    empty.location.z += 0.5
    bpy.context.view_layer.update()
    moved = mesh_io.read_positions(obj.data)
    binding = session.lookup(obj, mesh_io.topology_signature(obj.data))
    report["live"] = {
        "backend": binding.deformer.stats.backend,
        "tip_dz": float((moved[tip, 2] - rest[tip, 2]).mean()),
    }

    addon_utils.disable(PACKAGE, default_set=True)
    report["after_disable"] = {
        "enabled": PACKAGE in [addon.module for addon in bpy.context.preferences.addons],
        "settings": hasattr(bpy.types.Object, "laplace_deform"),
        "script_alias": "laplace_addon" in sys.modules,
        "handlers": sum(
            getattr(handler, "__module__", "").startswith(PACKAGE)
            for handler in bpy.app.handlers.depsgraph_update_post
        ),
    }
    print("RESULT " + json.dumps(report))


def build_samples(report, checkout, out, session):
    import runpy

    script = os.path.join(checkout, "samples", "build_scenes.py")
    sys.argv = [script, "--", "--out", out, "--only", "twist_bar"]
    try:
        runpy.run_path(script, run_name="__main__")
    except SystemExit as done:
        report["samples_exit"] = done.code
    bar = bpy.data.objects["Bar"]
    binding = session.lookup_any(bar)  # the installed extension's session, not the checkout's
    report["samples"] = {
        "enabled": PACKAGE in [addon.module for addon in bpy.context.preferences.addons],
        "bound_by_extension": binding is not None,
        "backend": None if binding is None else binding.deformer.stats.backend,
        "saved": os.path.exists(os.path.join(out, "twist_bar.blend")),
    }


main()
