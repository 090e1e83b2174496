"""``DeformError``: what every Blender entry point raises on bad input, before writing anything."""

import traceback


class DeformError(ValueError):
    """Bad input from the user or the scene; the message says what and how to fix it."""


def unexpected(obj, error):
    """A ``DeformError`` for `error`, raised by no check while solving `obj`: a defect.

    The handlers and timers report it on the object's panel, as any failure, and
    go on with the other objects; its traceback goes to the console, for a report.
    """
    if isinstance(error, MemoryError):
        return DeformError(f"cannot solve '{obj.name}': out of memory")
    traceback.print_exception(error)
    return DeformError(
        f"cannot solve '{obj.name}': internal error ({type(error).__name__}: {error}); "
        "the system console has the details"
    )
