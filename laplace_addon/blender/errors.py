"""``DeformError``: what every Blender entry point raises on bad input, before writing anything."""


class DeformError(ValueError):
    """Bad input from the user or the scene; the message says what and how to fix it."""
