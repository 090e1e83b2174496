"""One way for tests to run Python in a fresh interpreter (bpy's state stays apart)."""

import os
import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def run_python(
    *arguments, cwd=REPOSITORY, environment=None, path=REPOSITORY, timeout=600, preexec_fn=None
):
    """``python ARGUMENTS…`` with this interpreter, its output captured as text.

    `path` goes first on ``PYTHONPATH`` (None: ``PYTHONPATH`` is dropped, as a
    fresh checkout would run); `environment` adds or overrides variables. The
    caller checks the return code, so that it can show stderr in its message.
    `preexec_fn` runs in the child before Python starts (to set a resource limit).
    """
    variables = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    if path is not None:
        variables["PYTHONPATH"] = str(path)
    variables.update(environment or {})
    return subprocess.run(
        [sys.executable, *map(str, arguments)],
        cwd=cwd,
        env=variables,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        preexec_fn=preexec_fn,
    )
