"""Laplace: detail-preserving Laplacian surface editing for Blender.

``laplace_addon.core`` is the engine (numpy/scipy only) and never imports ``bpy``;
``laplace_addon.blender`` is the Blender layer, imported only by ``register``
and by the first use of the scripting API, so the engine and the command line
work without Blender.

From a checkout this package is ``laplace_addon``. Installed as an extension it is
``bl_ext.<repository>.laplace_deform.laplace_addon`` and nothing else: an
extension may add no top-level module (Blender lists one as a policy
violation), so scripts import it under that name, e.g.
``from bl_ext.user_default.laplace_deform import laplace_addon``.
"""

NUMPY_MISSING = (
    "Laplace Deform needs numpy, which this Blender's Python lacks (Blender builds that use "
    "the system Python, such as Debian's): install python3-numpy, or use a blender.org build"
)


def register():
    try:
        import numpy  # noqa: F401 (Blender bundles it; a system Python may not have it)
    except ImportError:
        # One line in Blender's report instead of an import chain through the whole add-on.
        raise ImportError(NUMPY_MISSING) from None
    from . import blender

    blender.register()


def unregister():
    from . import blender

    blender.unregister()


# The scripting API, loaded with the Blender layer on first use (``blender.api``).
_SCRIPTING_API = (
    "deform_object",
    "bind",
    "unbind",
    "reset",
    "apply",
    "apply_as_shape_key",
    "DeformError",
)


def __getattr__(name):
    if name in _SCRIPTING_API:
        from .blender import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
