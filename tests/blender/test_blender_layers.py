"""The Blender layer's modules: what loads alone, the options it offers, the scripting lifecycle."""

import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

import laplace_addon
from laplace_addon.blender import mesh_io, options, session, stored
from laplace_addon.blender.errors import DeformError
from laplace_addon.blender.preferences import LaplacePreferences
from laplace_addon.blender.properties import LaplaceDeformSettings
from laplace_addon.core import options as core_options

from .conftest import activate, add_empty, make_strip, set_up_handles

ROOT = Path(__file__).resolve().parents[2]
UI_MODULES = ("operators", "panels", "properties", "handlers", "preferences", "scheduler")


def run_python(script):
    return subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, check=False
    )


def test_mesh_io_loads_without_the_ui():
    listed = ", ".join(repr(f"laplace_addon.blender.{name}") for name in UI_MODULES)
    result = run_python(
        "import sys\n"
        "from laplace_addon.blender import mesh_io\n"
        f"print(sorted(name for name in ({listed},) if name in sys.modules))\n"
    )
    assert result.returncode == 0, result.stderr
    # The last line: bpy 5.3 prints its colour management config on import.
    assert result.stdout.splitlines()[-1] == "[]"


def test_roles_and_session_import_without_bpy():
    result = run_python(
        "import sys; sys.modules['bpy'] = None\n"  # any `import bpy` now raises ImportError
        "from laplace_addon.blender import roles, session\n"
        "print(roles.ROLE_FIRST_HANDLE)\n"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "2"


def test_blender_offers_exactly_what_core_options_records():
    settings = set(LaplaceDeformSettings.__annotations__)
    preferences = set(LaplacePreferences.__annotations__)
    assert set(options.OPTION_OF_SETTING) <= settings
    assert set(options.PREFERRED) <= preferences
    offered = set(options.OPTION_OF_SETTING.values()) | set(options.PREFERRED)
    assert offered == set(core_options.OFFERED["blender"])
    # No other setting or preference is an engine option under its own name.
    fields = set(core_options.DeformOptions.__dataclass_fields__)
    assert (settings | preferences) & fields <= offered


def test_the_offered_choices_are_the_engines(addon):
    obj = make_strip()
    properties = obj.laplace_deform.bl_rna.properties
    for setting, option in options.OPTION_OF_SETTING.items():
        choices = core_options.choices(option)
        if choices is not None:
            assert tuple(item.identifier for item in properties[setting].enum_items) == choices
        # Float properties are single precision.
        assert properties[setting].default == pytest.approx(core_options.default(option)), setting


def test_deform_options_take_the_settings_and_the_preferences(addon):
    obj = make_strip()
    settings = obj.laplace_deform
    settings.method, settings.iterations, settings.keep_negative_weights = "lse", 4, True
    built = options.deform_options(settings)
    assert (built.method, built.max_iterations, built.keep_negative_weights) == ("lse", 4, True)
    assert built.backend == "auto" and built.lse_solver == "auto"  # the preferences' defaults
    assert options.deform_options(settings, backend="superlu").backend == "superlu"


@pytest.mark.parametrize(
    ("method", "change", "rebuilds"),
    [
        ("lse", {"iterations": 3}, False),
        ("lse", {"keep_negative_weights": True}, False),
        ("naive", {"tolerance": 0.5}, False),
        ("lse", {"soft_weight": 2.0}, False),  # hard constraints: no penalty
        ("arap", {"iterations": 3}, True),
        ("lse", {"weights": "uniform"}, True),
    ],
)
def test_a_setting_the_method_does_not_use_keeps_the_binding(addon, method, change, rebuilds):
    obj = make_strip()
    empty = set_up_handles(obj, method=method)
    activate(obj)
    assert bpy.ops.laplace.bind() == {"FINISHED"}
    first = session.lookup_any(obj)
    for name, value in change.items():
        setattr(obj.laplace_deform, name, value)
    empty.location.z += 0.5
    bpy.context.view_layer.update()

    assert obj.laplace_deform.status == ""
    assert (session.lookup_any(obj) is not first) == rebuilds
    tip = mesh_io.vertex_group_indices(obj, "tip")
    rest = stored.rest_positions(obj)
    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[tip, 2], rest[tip, 2] + 0.5, atol=1e-5
    )


def test_scripts_bind_reset_apply_and_unbind_without_an_operator_context(addon):
    obj = make_strip()
    empty = set_up_handles(obj, method="lse")
    # Another object active: the scripting API acts on the object it is given.
    add_empty("Elsewhere", (5.0, 0.0, 0.0))
    activate(bpy.data.objects["Elsewhere"])
    rest = mesh_io.read_positions(obj.data)
    tip = mesh_io.vertex_group_indices(obj, "tip")

    info = laplace_addon.bind(obj)
    assert info["object"] == "Strip" and info["handles"] == 1 and info["status"] == ""
    assert info["unknowns"] > 0 and obj.laplace_deform.is_bound
    assert info["drag_model"] == ""  # lse has no drag model; arap names what it runs
    obj.laplace_deform.method = "arap"
    assert laplace_addon.bind(obj)["drag_model"] == "iterations"  # "auto" at this size
    obj.laplace_deform.method = "lse"
    assert laplace_addon.bind(obj)["drag_model"] == ""
    empty.location.z += 1.0
    bpy.context.view_layer.update()
    np.testing.assert_allclose(
        mesh_io.read_positions(obj.data)[tip, 2], rest[tip, 2] + 1.0, atol=1e-5
    )

    laplace_addon.reset(obj)
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), rest, atol=1e-6)
    assert empty.location.z == pytest.approx(rest[tip, 2].mean(), abs=1e-6)

    empty.location.z += 1.0
    bpy.context.view_layer.update()
    posed = mesh_io.read_positions(obj.data)
    laplace_addon.apply(obj)
    assert not obj.laplace_deform.is_bound and not stored.has_rest(obj)
    np.testing.assert_array_equal(mesh_io.read_positions(obj.data), posed)

    laplace_addon.bind(obj)
    assert laplace_addon.unbind(obj) == ""
    np.testing.assert_allclose(mesh_io.read_positions(obj.data), posed, atol=1e-6)
    with pytest.raises(DeformError, match="has no stored rest shape"):
        laplace_addon.reset(obj)


def test_stored_read_names_what_is_missing(bound_strip):
    obj, _ = bound_strip
    record = stored.read(obj)
    assert record.handle_count == 1 and record.rest.shape == (len(obj.data.vertices), 3)
    assert record.topology == mesh_io.topology_signature(obj.data)
    mesh_io.remove_attribute(obj.data, stored.ROLE_ATTRIBUTE)
    with pytest.raises(DeformError, match=r"of 'Strip' holds no stored binding .*: Bind again"):
        stored.read(obj)
