"""Scenes a working artist makes: hidden or excluded Empties, linked duplicates, swapped
meshes, groups edited after Bind, Empties that follow their own mesh, deleted Empties,
library overrides. Each is refused or stops Live with a message, and nothing is written."""

import bpy
import numpy as np
import pytest

from laplace_addon.blender import mesh_io

from .conftest import activate, make_strip, set_up_handles


def positions(obj):
    return mesh_io.read_positions(obj.data)


def update():
    bpy.context.view_layer.update()


# Library overrides --------------------------------------------------------------


def test_a_mesh_linked_from_a_library_is_refused_and_untouched(addon, tmp_path):
    obj = make_strip()
    set_up_handles(obj)
    library_path = str(tmp_path / "library.blend")
    bpy.ops.wm.save_as_mainfile(filepath=library_path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(library_path, link=True) as (_source, target):
        target.objects = ["Strip"]
    linked = target.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    obj = linked.override_create(remap_local_usages=True)
    update()
    assert obj.override_library is not None and obj.data.library is not None
    before = positions(obj)
    activate(obj)

    for operator in ("bind", "reset", "deform"):
        with pytest.raises(RuntimeError, match=r"linked from the library .*make it local"):
            getattr(bpy.ops.laplace, operator)()
        np.testing.assert_array_equal(positions(obj), before)
    assert not obj.laplace_deform.is_bound
