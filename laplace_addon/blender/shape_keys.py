"""Laplace's output as a shape key of its own, for meshes with shape keys (or asked to).

A mesh with shape keys shows, whatever its vertex positions hold,

    B + Σ_k value_k (K_k − R_k)        (B the reference key "Basis", R_k key k's relative key)

so Laplace writes its solved shape V into a key of its own, ``SHAPE_KEY_NAME``
("Laplace"), relative to the Basis and made at value 1: the mesh shows V with
every other key blended on top, and keying the Laplace key's value animates
the edit's strength (value v shows B + v (V − B)). The rest shape is the Basis.
A mesh without keys writes its vertex positions, unless its ``output`` setting
is ``"SHAPE_KEY"``: then the first write makes a Basis (from the rest shape) and
the Laplace key, and ``MADE_KEYS_KEY`` on the mesh remembers that Laplace made
them, so that Unbind and Apply leave it without keys again.

What each lifecycle step does to the keys:

- Reset writes the Basis into the Laplace key (the edit vanishes, the key stays);
- Unbind removes the Laplace key;
- Apply (the current shape becomes the rest) adds the key's displacement
  D = v (V − B) to every other key, the Basis included, and removes it: the
  mesh shows the same shape, whose rest is now B + D;
- ``keep_as_shape_key`` (Apply as Shape Key) keeps the edit as a named key.

Every read and write is one ``foreach_get``/``foreach_set`` of a key's "co".
"""

import numpy as np

from . import mesh_io

SHAPE_KEY_NAME = "Laplace"
MADE_KEYS_KEY = "_laplace_made_shape_keys"  # ID property on the mesh, see the module docstring


def setting(obj, name, default):
    """`obj.laplace_deform.<name>`, or `default` for a script that runs unregistered."""
    settings = getattr(obj, "laplace_deform", None)
    return default if settings is None else getattr(settings, name)


def uses_shape_key(obj):
    """Whether Laplace writes `obj`'s shape into its shape key rather than the positions."""
    return obj.data.shape_keys is not None or setting(obj, "output", "MESH") == "SHAPE_KEY"


def makes_basis(obj):
    """Whether the next ``write`` makes a Basis: a shape-key output on a mesh without keys."""
    return obj.data.shape_keys is None and uses_shape_key(obj)


def laplace_key(obj):
    """`obj`'s Laplace shape key, or None."""
    keys = obj.data.shape_keys
    return None if keys is None else keys.key_blocks.get(SHAPE_KEY_NAME)


def read_key(key_block):
    """The (n, 3) float64 coordinates of a shape key."""
    buffer = np.empty(len(key_block.data) * 3, dtype=np.float32)
    key_block.data.foreach_get("co", buffer)
    return buffer.reshape(-1, 3).astype(np.float64)


def write_key(key_block, positions):
    """Set a shape key's coordinates from (n, 3) `positions`; returns the float32 (3n,) written."""
    buffer = np.ascontiguousarray(positions, dtype=np.float32).ravel()
    key_block.data.foreach_set("co", buffer)
    return buffer


def reference_positions(obj):
    """(n, 3) float64: the Basis of a mesh with shape keys, else its vertex positions."""
    keys = obj.data.shape_keys
    if keys is None:
        return mesh_io.read_positions(obj.data)
    return read_key(keys.reference_key)


def shown_positions(obj):
    """(n, 3) float64: what Laplace last wrote, in the key or the positions it writes to.

    Before the Laplace key exists that is the Basis, which it starts from.
    """
    if not uses_shape_key(obj):
        return mesh_io.read_positions(obj.data)
    key = laplace_key(obj)
    return read_key(key) if key is not None else reference_positions(obj)


def blended_positions(obj, depsgraph):
    """(n, 3) float64: the shape keys' blend as Blender shows it, before any modifier.

    The keys' mix (values, vertex-group masks, mutes) is what the depsgraph
    evaluates; the object's modifiers are switched off for that evaluation and
    back on after it, so the vertices keep their count and order.
    """
    switched = [modifier for modifier in obj.modifiers if modifier.show_viewport]
    for modifier in switched:
        modifier.show_viewport = False
    try:
        depsgraph.update()
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            return mesh_io.read_positions(mesh)
        finally:
            evaluated.to_mesh_clear()
    finally:
        for modifier in switched:
            modifier.show_viewport = True
        depsgraph.update()


def check_reference(obj):
    """Raise ``ValueError`` when the Laplace key has become the reference key (Basis deleted)."""
    keys = obj.data.shape_keys
    if keys is not None and keys.reference_key.name == SHAPE_KEY_NAME:
        raise ValueError(
            f"the shape key '{SHAPE_KEY_NAME}' of '{obj.name}' is its reference key (was the "
            "Basis deleted?): rename it, or add a Basis above it"
        )


def write(obj, positions, rest=None):
    """Write (n, 3) `positions` where `obj` shows Laplace's shape; returns the float32 (3n,).

    Into the Laplace key when ``uses_shape_key``, made on first use relative to
    the Basis at value 1 (a Basis is made first, from (n, 3) `rest` if given, for
    a mesh without keys); else into the vertex positions.
    """
    mesh = obj.data
    if not uses_shape_key(obj):
        return mesh_io.write_positions(mesh, positions)
    if makes_basis(obj):
        if rest is not None:
            mesh_io.write_positions(mesh, rest)
        obj.shape_key_add(name="Basis", from_mix=False)
        mesh[MADE_KEYS_KEY] = True
    key = laplace_key(obj)
    if key is None:
        key = obj.shape_key_add(name=SHAPE_KEY_NAME, from_mix=False)
        key.value = 1.0
    key.relative_key = mesh.shape_keys.reference_key
    written = write_key(key, positions)
    # The key is an ID of its own: without its tag the evaluated mesh keeps the old copy.
    mesh.shape_keys.update_tag()
    mesh.update()
    return written


def remove(obj):
    """Remove the Laplace key; and the Basis too when Laplace made it and nothing else is left."""
    key = laplace_key(obj)
    if key is None:
        return
    obj.shape_key_remove(key)
    _drop_made_keys(obj)


def apply_into_basis(obj):
    """Add the Laplace key's displacement v (V − B) to every other key and remove it.

    The mesh shows the same shape before and after; its Basis is that shape's rest.
    """
    key = laplace_key(obj)
    if key is None:
        return
    keys = obj.data.shape_keys
    displacement = 0.0 if key.mute else key.value * (read_key(key) - read_key(keys.reference_key))
    obj.shape_key_remove(key)
    for other in keys.key_blocks:
        write_key(other, read_key(other) + displacement)
    mesh_io.write_positions(obj.data, read_key(keys.reference_key))
    keys.update_tag()
    _drop_made_keys(obj)


def keep_as_shape_key(obj, name, rest, current):
    """Keep the shape shown as a shape key `name` of the user's; returns the key's name.

    With the Laplace key, that key is renamed (Blender adds a suffix if the name
    is taken); without keys, a Basis is made from (n, 3) `rest` and the key from
    (n, 3) `current`, at value 1. Either way the keys are the user's from now on.
    """
    mesh = obj.data
    key = laplace_key(obj)
    if key is None:
        if mesh.shape_keys is None:
            mesh_io.write_positions(mesh, rest)
            obj.shape_key_add(name="Basis", from_mix=False)
        key = obj.shape_key_add(name=name, from_mix=False)
        key.relative_key = mesh.shape_keys.reference_key
        write_key(key, current)
        key.value = 1.0
    key.name = name
    if MADE_KEYS_KEY in mesh:
        del mesh[MADE_KEYS_KEY]
    mesh.shape_keys.update_tag()
    mesh.update()
    return key.name


def _drop_made_keys(obj):
    mesh = obj.data
    keys = mesh.shape_keys
    if MADE_KEYS_KEY not in mesh:
        return
    if keys is not None and len(keys.key_blocks) == 1:
        basis = read_key(keys.reference_key)
        obj.shape_key_clear()
        mesh_io.write_positions(mesh, basis)
    del mesh[MADE_KEYS_KEY]
