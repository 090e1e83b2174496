"""The command line, ``python -m laplace_addon deform``.

``options`` and ``progress`` are pure (numpy only) and read files through
:mod:`laplace_addon.io`; ``mesh_files`` reaches ``bpy`` for PLY, STL and ``.blend``.
Nothing else in the package imports this one.
"""
