"""Keep C-level prints (Blender's "OBJ import of … took …") off the process's stdout and stderr.

They would land in the middle of ``--json`` output and after the one error
line of a failed run; Blender's operator errors still arrive as
``RuntimeError`` messages.
"""

import contextlib
import os
import sys


@contextlib.contextmanager
def quiet_output():
    """Point file descriptors 1 and 2 at ``os.devnull`` for the block, then restore them."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for descriptor in (*saved, null):
            os.close(descriptor)
