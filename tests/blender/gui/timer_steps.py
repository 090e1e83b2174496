"""What the GUI checks share: timer steps that never leave Blender hanging.

The checks run as ``blender --python check_*.py``, with this folder put on ``sys.path``.
"""

import traceback

import bpy


def step(function):
    """`function` as a timer callback: its return value (the interval to the next call, or
    None); any exception is printed with a failing ``LAPLACE-CHECK`` line and quits Blender."""

    def run():
        try:
            return function()
        except Exception:
            traceback.print_exc()
            print("LAPLACE-CHECK failed", flush=True)
            bpy.ops.wm.quit_blender()
        return None

    return run
