"""Registration, preferences, the panel's draw code, and the engine without bpy."""

import sys
from pathlib import Path

import addon_utils
import bpy
import pytest

import laplace_addon
from laplace_addon.blender import handlers, mesh_io, preferences
from tests.subprocesses import run_python

from .conftest import activate, make_strip, set_up_handles
from .layouts import RecordingLayout

ROOT = Path(__file__).resolve().parents[2]
OUR_HANDLERS = {
    "depsgraph_update_post": handlers.on_depsgraph_update,
    "frame_change_post": handlers.on_frame_change,
    "load_post": handlers.on_file_loaded,
    "undo_post": handlers.on_data_reloaded,
    "redo_post": handlers.on_data_reloaded,
}


def handler_counts():
    return {
        name: sum(1 for item in getattr(bpy.app.handlers, name) if item is handler)
        for name, handler in OUR_HANDLERS.items()
    }


def run_in_a_fresh_interpreter(script):
    return run_python("-c", script, cwd=ROOT)


def test_register_and_unregister_twice_cleanly(empty_scene):
    for _ in range(2):
        laplace_addon.register()
        assert hasattr(bpy.types.Object, "laplace_deform")
        assert hasattr(bpy.types, "LAPLACE_PT_deform") and hasattr(bpy.types, "LAPLACE_UL_handles")
        for operator in (
            "add_handle",
            "remove_handle",
            "bind",
            "unbind",
            "deform",
            "reset",
            "apply",
        ):
            assert getattr(bpy.ops.laplace, operator).get_rna_type().identifier
        assert set(handler_counts().values()) == {1}

        laplace_addon.unregister()
        assert not hasattr(bpy.types.Object, "laplace_deform")
        assert not hasattr(bpy.types, "LAPLACE_PT_deform")
        assert set(handler_counts().values()) == {0}


def test_a_reload_of_the_handlers_leaves_no_subscription_behind():
    # register() clears the subscription of the owner it knows: a new owner after a
    # reload would leave the old subscription behind, which crashes bpy 4.2 at exit.
    # In a process of its own, so that the reload touches no other test.
    script = (
        "import importlib\n"
        "import laplace_addon\n"
        "from laplace_addon.blender import handlers\n"
        "laplace_addon.register()\n"
        "owner = handlers._SUBSCRIPTION_OWNER\n"
        "importlib.reload(handlers)\n"
        "assert handlers._SUBSCRIPTION_OWNER is owner\n"
        "handlers.register()\n"
        "laplace_addon.unregister()\n"
    )
    result = run_in_a_fresh_interpreter(script)
    assert result.returncode == 0, result.stderr


def test_the_engine_and_the_package_import_without_bpy():
    script = (
        "import sys; sys.modules['bpy'] = None\n"  # any `import bpy` now raises ImportError
        "import laplace_addon, laplace_addon.core\n"
        "assert 'laplace_addon.blender' not in sys.modules\n"
        "try:\n"
        "    laplace_addon.deform_object\n"
        "except ImportError:\n"
        "    print('lazy')\n"
    )
    result = run_in_a_fresh_interpreter(script)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "lazy"


def test_preferences_fall_back_to_defaults_when_the_addon_is_not_enabled(addon):
    assert bpy.context.preferences.addons.get(preferences.ADDON_PACKAGE) is None
    assert preferences.current() == preferences.DEFAULTS
    obj = make_strip()
    set_up_handles(obj)
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}


def test_enabled_addon_preferences_choose_the_solver(empty_scene):
    # Enabled as an add-on module, Blender keeps preferences under its name.
    assert preferences.ADDON_PACKAGE == "laplace_addon"
    addon_utils.enable("laplace_addon", default_set=True)
    try:
        addon_preferences = bpy.context.preferences.addons["laplace_addon"].preferences
        addon_preferences.backend = "superlu"
        assert preferences.current().backend == "superlu"
        obj = make_strip()
        set_up_handles(obj)
        activate(obj)
        bpy.ops.laplace.bind()

        from laplace_addon.blender import session

        binding = session.lookup(obj, mesh_io.topology_signature(obj.data))
        assert binding.deformer.stats.backend == "superlu"

        # The LSE solver preference reaches the next bind of an lse object.
        addon_preferences.lse_solver = "iterative"
        assert preferences.current().lse_solver == "iterative"
        obj.laplace_deform.method = "lse"
        assert bpy.ops.laplace.bind() == {"FINISHED"}
        binding = session.lookup(obj, mesh_io.topology_signature(obj.data))
        assert binding.deformer.stats.lse_solver == "iterative"
    finally:
        addon_utils.disable("laplace_addon", default_set=True)
    assert not hasattr(bpy.types.Object, "laplace_deform")


@pytest.mark.parametrize("bound", [False, True])
def test_panel_draws_existing_properties_and_operators(addon, bound):
    obj = make_strip()
    set_up_handles(obj)
    activate(obj)
    if bound:
        bpy.ops.laplace.bind()
        obj.laplace_deform.method = "lse"  # differs from the binding's: the panel says so
    obj.laplace_deform.status = "something went wrong"
    calls = []
    panel = type("PanelStandIn", (), {"layout": RecordingLayout(calls)})()

    bpy.types.LAPLACE_PT_deform.draw(panel, bpy.context)
    bpy.types.LAPLACE_UL_handles.draw_item(
        None,
        bpy.context,
        RecordingLayout(calls),
        obj.laplace_deform,
        obj.laplace_deform.handles[0],
        0,
        None,
        "",
    )

    for kind, args, _ in calls:
        if kind in ("prop", "prop_search"):
            assert args[1] in args[0].bl_rna.properties, args[1]
        if kind == "operator":
            category, name = args[0].split(".")
            assert getattr(getattr(bpy.ops, category), name).get_rna_type()
    operators = {args[0] for kind, args, _ in calls if kind == "operator"}
    assert ("laplace.unbind" if bound else "laplace.bind") in operators
    labels = [kwargs.get("text") for kind, _, kwargs in calls if kind == "label"]
    assert "something went wrong" in labels
    changed = "Solver settings changed: they apply at the next update"
    assert (changed in " ".join(labels)) == bound
    drawn = {args[1] for kind, args, _ in calls if kind in ("prop", "prop_search")}
    assert {"anchor_group", "roi_group", "method", "live", "vertex_group", "empty"} <= drawn


def draw_panels(context):
    """The calls of one draw of the main panel and, when it polls, the ARAP sub-panel."""
    calls = []
    for panel_type in (
        bpy.types.LAPLACE_PT_deform,
        bpy.types.LAPLACE_PT_arap,
        bpy.types.LAPLACE_PT_symmetry,
    ):
        if panel_type.poll(context):
            panel = type("PanelStandIn", (), {"layout": RecordingLayout(calls)})()
            if hasattr(panel_type, "draw_header"):
                panel_type.draw_header(panel, context)
            panel_type.draw(panel, context)
    return calls


@pytest.mark.parametrize("method", ["naive", "lse", "arap"])
def test_panel_shows_the_arap_settings_for_arap_only(addon, method):
    obj = make_strip()
    set_up_handles(obj, method=method)
    activate(obj)

    calls = draw_panels(bpy.context)

    drawn = {args[1] for kind, args, _ in calls if kind == "prop"}
    arap_settings = {"iterations", "tolerance", "keep_negative_weights"}
    assert drawn & arap_settings == (arap_settings if method == "arap" else set())
    assert bpy.types.LAPLACE_PT_arap.poll(bpy.context) == (method == "arap")


@pytest.mark.parametrize("weights", ["cotangent", "uniform"])
def test_keep_negative_weights_is_greyed_out_with_uniform_weights(addon, weights):
    obj = make_strip()
    set_up_handles(obj, method="arap")
    obj.laplace_deform.weights = weights
    activate(obj)

    calls = draw_panels(bpy.context)

    inactive = {args[0] for kind, args, _ in calls if kind == "inactive prop"}
    expected = {"keep_negative_weights"} if weights == "uniform" else set()
    assert inactive & {"keep_negative_weights"} == expected


def test_root_shim_exposes_register_only_when_imported_as_a_package():
    import importlib.util

    as_package = importlib.util.spec_from_file_location(
        "any_checkout_name", ROOT / "__init__.py", submodule_search_locations=[str(ROOT)]
    )
    package = importlib.util.module_from_spec(as_package)
    sys.modules["any_checkout_name"] = package
    try:
        as_package.loader.exec_module(package)
        assert package.register.__module__ == "any_checkout_name.laplace_addon"
        assert package.unregister.__module__ == "any_checkout_name.laplace_addon"
    finally:
        for name in [name for name in sys.modules if name.startswith("any_checkout_name")]:
            del sys.modules[name]

    # Run as a plain file (no package, as when a tool executes it by path): a no-op.
    import runpy

    assert "register" not in runpy.run_path(str(ROOT / "__init__.py"))


def test_register_without_numpy_says_so_in_one_line():
    script = (
        "import sys, traceback\n"
        "import bpy\n"  # bpy loads first, as in Blender
        "sys.modules['numpy'] = None\n"  # now `import numpy` raises ImportError
        "import laplace_addon\n"
        "try:\n"
        "    laplace_addon.register()\n"
        "except ImportError as error:\n"
        "    print(''.join(traceback.format_exception_only(error)), end='')\n"
        "    print('chained' if error.__cause__ or not error.__suppress_context__ else 'alone')\n"
        "print(hasattr(bpy.types.Object, 'laplace_deform'))\n"
    )
    result = run_in_a_fresh_interpreter(script)
    assert result.returncode == 0, result.stderr
    # The last lines: bpy 5.3 prints its colour management config on import.
    message, chained, registered = result.stdout.splitlines()[-3:]
    assert message == f"ImportError: {laplace_addon.NUMPY_MISSING}"
    assert "install python3-numpy" in message
    assert (chained, registered) == ("alone", "False")


def test_unregister_mirrors_register_and_is_idempotent(empty_scene):
    laplace_addon.register()
    laplace_addon.register()  # replaces the first registration, never stacks
    assert set(handler_counts().values()) == {1}
    laplace_addon.unregister()
    laplace_addon.unregister()  # Blender's unregister, then the atexit one: nothing left
    assert not hasattr(bpy.types.Object, "laplace_deform")
    assert not hasattr(bpy.types, "LAPLACE_PT_deform")
    assert set(handler_counts().values()) == {0}
