"""The command line of the atheris targets: `--replay PATH...` runs every input once outside
libFuzzer, which ends the process without Python's exit hooks (`make fuzz-coverage` measures
line coverage this way); anything else goes to atheris.

atheris 3.0's comparison hook (``atheris._trace_cmp``, which every instrumented comparison calls)
returns the comparison's result with one reference too many: nothing is lost for bools and
small ints, but every numpy comparison's mask is kept (~40 KB per execution of the sequence
grid: the 2 GB -rss_limit_mb within a minute). :func:`plug_compare_leak` wraps the hook to drop
that reference, where the hook in use keeps it."""

import ctypes
import os
import sys


def check_frame_counters(frame) -> None:
    """A sequence frame's counters add up (placed + invalid + dropped = read, none negative)
    and its valid cells hold finite points: the rule both point-cloud targets check."""
    import numpy as np

    m = frame.meta
    if min(m["points_invalid"], m["points_dropped"], m["collisions"]) < 0:
        raise AssertionError(f"negative counter in {m}")
    if frame.num_valid != m["points_in"] - m["points_invalid"] - m["points_dropped"]:
        raise AssertionError(f"{frame.num_valid} placed, counters {m}")
    if not np.isfinite(frame.xyz[frame.valid]).all():
        raise AssertionError("a valid cell holds a non-finite point")


def replay(one, paths) -> int:
    """Every file (or every file in each folder) once."""
    n = 0
    for p in paths:
        files = sorted(os.path.join(p, f) for f in os.listdir(p)) if os.path.isdir(p) else [p]
        for f in files:
            with open(f, "rb") as fh:
                one(fh.read())
            n += 1
    print(f"replayed {n} inputs")
    return 0


_probe = None  # an instrumented comparison, made once
_checked = None  # the atheris._trace_cmp last checked (atheris.Fuzz binds a new one)


def _hook_keeps_result() -> bool:
    """Whether an instrumented comparison's result comes back with an extra reference."""
    global _probe
    import atheris

    if _probe is None:
        _probe = atheris.instrument_func(lambda a, b: a < b)

    class Result:
        pass

    class Left:
        def __lt__(self, other):
            return Result()

    return sys.getrefcount(_probe(Left(), 0)) > sys.getrefcount(Result())


def plug_compare_leak() -> None:
    """Wrap atheris' comparison hook, if it keeps its results, to drop the extra reference;
    cheap when the hook in use was checked already."""
    global _checked
    import atheris

    if atheris._trace_cmp is _checked:
        return
    if _hook_keeps_result():
        traced, decref = atheris._trace_cmp, ctypes.pythonapi.Py_DecRef
        decref.argtypes = [ctypes.py_object]

        def trace_cmp(*args):
            result = traced(*args)
            decref(result)
            return result

        atheris._trace_cmp = trace_cmp
    _checked = atheris._trace_cmp


def main(one) -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--replay":
        plug_compare_leak()
        sys.exit(replay(one, sys.argv[2:]))
    import atheris

    def plugged(data: bytes) -> None:
        plug_compare_leak()  # atheris.Fuzz binds its hooks anew once it runs
        one(data)

    atheris.Setup(sys.argv, plugged)
    atheris.Fuzz()
