"""Fresh-process memory measurement of one phase: ``python -m bench.worker SPEC SYSTEM PHASE``.

SPEC is a case's JSON ``spec`` (``meshes.build_case``); prints one JSON line
(``timing.measure_memory``). Only the system's own modules are imported, so a
process measuring the engine holds neither ``bpy`` nor libigl.
"""

import json
import sys


def system_class(name):
    """The class measuring system `name`, imported only when asked for.

    ``project@BACKEND`` is the project with every factorization on BACKEND
    (``--compare-backend``), ``project`` the project as configured (``auto``).
    """
    if name == "project":
        from .project import Project

        return Project
    if name.startswith("project@"):
        from .project import with_backend

        return with_backend(name.partition("@")[2])
    if name == "blender":
        from .modifier import BlenderModifier

        return BlenderModifier
    if name == "libigl":
        from .libigl_arap import Libigl

        return Libigl
    raise ValueError(f"unknown system {name!r}")


def main(arguments):
    from .meshes import build_case
    from .timing import measure_memory

    spec, system_name, phase = json.loads(arguments[0]), arguments[1], arguments[2]
    system = system_class(system_name)(build_case(spec))
    measured = measure_memory(system, phase)
    system.close()
    print(json.dumps(measured))


if __name__ == "__main__":
    main(sys.argv[1:])
