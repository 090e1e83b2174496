"""``deform_options``: the one place the Blender layer turns its settings into ``DeformOptions``.

An object's settings (``obj.laplace_deform``) and ``deform_object``'s keyword
arguments share their names, listed in ``OPTION_OF_SETTING`` with the engine
option each sets; the add-on preferences give ``PREFERRED`` (backend and LSE
solver) unless a script chooses them. Together they are what Blender offers,
``core.options.OFFERED["blender"]``; every other option keeps its default.
"""

from ..core.options import DeformOptions
from . import preferences

# Setting (and deform_object keyword, but for drag_model: a one-shot deform
# converges, it has no drag) → DeformOptions field.
OPTION_OF_SETTING = {
    "method": "method",
    "weights": "weights",
    "constraints": "constraints",
    "soft_weight": "soft_weight",
    "iterations": "max_iterations",
    "tolerance": "tolerance",
    "keep_negative_weights": "keep_negative_weights",
    "drag_model": "drag_model",
}
# Options the add-on preferences hold, under the same names.
PREFERRED = ("backend", "lse_solver")


def setting_values(settings):
    """{setting name: value} of an object's ``laplace_deform`` settings, for ``deform_options``."""
    return {name: getattr(settings, name) for name in OPTION_OF_SETTING}


def deform_options(settings=None, **chosen):
    """The ``DeformOptions`` Blender solves with.

    Parameters
    ----------
    settings : optional ``obj.laplace_deform``, whose values are taken
    chosen : values by setting name (``deform_object``'s keywords), and
        ``backend`` / ``lse_solver``; None stands for the preferences' value

    Raises ``ValueError`` (``DeformOptions``' own message) for a value it refuses.
    """
    values = setting_values(settings) if settings is not None else {}
    values.update(chosen)
    current = preferences.current()
    options = {
        OPTION_OF_SETTING[name]: value for name, value in values.items() if name not in PREFERRED
    }
    for name in PREFERRED:
        options[name] = getattr(current, name) if values.get(name) is None else values[name]
    return DeformOptions(**options)
