"""Laplace: detail-preserving Laplacian surface editing for Blender.

``laplace_addon.core`` is the engine (numpy/scipy only) and never imports ``bpy``;
``laplace_addon.blender`` is the Blender layer, imported only by ``register``
and by the first use of ``deform_object``, so the engine and the command line
work without Blender.

Installed as an extension this package is ``bl_ext.<repository>.laplace_deform.laplace_addon``;
``register`` also makes it importable as plain ``laplace_addon`` (unless a
``laplace_addon`` is already importable), so that scripts read the same
either way: ``import laplace_addon; laplace_addon.deform_object(...)``.
"""

import importlib.util
import sys

_PUBLIC_NAME = "laplace_addon"


def register():
    from . import blender

    blender.register()
    _alias_for_scripts()


def unregister():
    from . import blender

    _remove_script_alias()
    blender.unregister()


# The scripting API, loaded with the Blender layer on first use (``blender.api``).
_SCRIPTING_API = ("deform_object", "bind", "unbind", "reset", "apply", "DeformError")


def __getattr__(name):
    if name in _SCRIPTING_API:
        from .blender import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _alias_for_scripts():
    if __name__ == _PUBLIC_NAME or _PUBLIC_NAME in sys.modules:
        return
    if importlib.util.find_spec(_PUBLIC_NAME) is not None:
        return
    # Alias the loaded submodules too, so `import laplace_addon.core` finds these
    # modules instead of loading a second copy under the public name.
    prefix = __name__ + "."
    for name, module in list(sys.modules.items()):
        if name == __name__ or name.startswith(prefix):
            sys.modules[_PUBLIC_NAME + name[len(__name__) :]] = module


def _remove_script_alias():
    if __name__ == _PUBLIC_NAME:
        return
    own = sys.modules[__name__]
    if sys.modules.get(_PUBLIC_NAME) is not own:
        return
    prefix = __name__ + "."
    for name in [
        name for name in sys.modules if name == _PUBLIC_NAME or name.startswith("laplace_addon.")
    ]:
        module = sys.modules[name]
        if module is own or getattr(module, "__name__", "").startswith(prefix):
            del sys.modules[name]
