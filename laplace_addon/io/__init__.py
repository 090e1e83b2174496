"""Files and transforms shared by the command line, the samples and the benchmark (no ``bpy``).

- ``obj_text``: Wavefront OBJ read and rewritten byte for byte, in file order;
- ``ply_vertices``: a PLY's vertex coordinates as written (Blender's importer hides NaN);
- ``selection_files``: ``.sel``, ``.def`` and index files;
- ``transforms``: 4 × 4 affine handle motions and ``apply_affine``;
- ``console``: ``quiet_output``, which keeps Blender's C-level prints off stdout and stderr.

Imports go one way: ``core`` ← ``io`` ← ``cli``. Nothing here imports ``bpy``
or the command line.
"""
