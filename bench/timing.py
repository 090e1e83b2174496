"""Wall-clock samples of a system's phases, and peak memory in fresh processes.

Time: each sample is one ``run(phase)`` timed with ``perf_counter``, after an
untimed ``prepare(phase)`` that restores the state the phase starts from and a
``gc.collect()`` so that no collection of earlier garbage lands in the sample.

Memory: a fresh ``python -m bench.worker`` process per (case, system, phase)
builds the case and the state the phase needs, resets the kernel's resident
high-water mark (``/proc/self/clear_refs`` ← 5, Linux ≥ 4.0), runs the phase
once and reads ``VmHWM``. So ``peak_mb`` is the process's largest resident size
*during the phase* (interpreter, libraries, mesh and bound state included) and
``increment_mb`` its rise over the resident size at the start of the phase.
Without ``clear_refs`` it falls back to ``ru_maxrss``, which then also covers
the set-up, and says so in ``memory_method``.
"""

import gc
import json
import os
import subprocess
import sys
import time

CLEAR_REFS = "/proc/self/clear_refs"
HWM_METHOD = "VmHWM of a fresh process, reset by /proc/self/clear_refs before the phase"
MAXRSS_METHOD = "ru_maxrss of a fresh process (includes the phase's set-up)"


def sample(system, phase):
    """Wall-clock seconds of one ``system.run(phase)``, after its untimed ``prepare``."""
    system.prepare(phase)
    gc.collect()
    start = time.perf_counter()
    system.run(phase)
    return time.perf_counter() - start


def samples(system, phase, repeats):
    """`repeats` wall-clock seconds of ``system.run(phase)``."""
    system.setup(phase)
    return [sample(system, phase) for _ in range(repeats)]


def _status_kib(field):
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise KeyError(field)


def reset_peak():
    """Reset the resident high-water mark; the method string that then applies."""
    try:
        with open(CLEAR_REFS, "w") as handle:
            handle.write("5")
        _status_kib("VmHWM")
    except (OSError, KeyError):
        return MAXRSS_METHOD
    return HWM_METHOD


def resident_mb():
    """Current resident size in MiB, or None where /proc is not available."""
    try:
        return _status_kib("VmRSS") / 1024.0
    except (OSError, KeyError):
        return None


def peak_mb(method):
    """Peak resident size in MiB since the reset (or process start, for ru_maxrss)."""
    if method == HWM_METHOD:
        return _status_kib("VmHWM") / 1024.0
    import resource

    # Linux reports ru_maxrss in KiB, macOS in bytes.
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale / 2**20


def measure_memory(system, phase):
    """Peak memory of one ``run(phase)`` in this (fresh) process; see the module docstring."""
    system.setup(phase)
    system.prepare(phase)
    gc.collect()
    method = reset_peak()
    start = resident_mb()
    system.run(phase)
    peak = peak_mb(method)
    return {
        "peak_mb": peak,
        "start_mb": start,
        "increment_mb": None if start is None else peak - start,
        "memory_method": method,
    }


def memory_in_fresh_process(spec, system_name, phase, timeout=3600):
    """Run ``bench.worker`` for one phase in a new interpreter and return its JSON."""
    command = [sys.executable, "-m", "bench.worker", json.dumps(spec), system_name, phase]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run(
        command, cwd=root, capture_output=True, text=True, timeout=timeout, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(
            f"memory worker for {system_name}.{phase} failed ({done.returncode}):\n{done.stderr}"
        )
    # Blender may print to stdout; the worker's answer is its last line.
    return json.loads(done.stdout.strip().splitlines()[-1])
