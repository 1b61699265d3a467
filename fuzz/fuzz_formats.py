#!/usr/bin/env python3
"""atheris (libFuzzer for Python) target: the PCD / PLY / KITTI .bin / .npy / .npz readers.
Byte 0 picks the format; the rest is the file. Bad files must raise ValueError (lidarnn.Error
is one) or OSError, nothing else.

    python fuzz/fuzz_formats.py build/fuzz/seeds/fuzz_formats -runs=1000000
"""

import os
import sys
import tempfile

import atheris

with atheris.instrument_imports():
    import numpy as np  # noqa: F401 - imported under instrumentation with the readers
    from lidarnn import formats

SUFFIX = [".pcd", ".ply", ".bin", ".npy", ".npz"]
PATH = os.path.join(tempfile.gettempdir(), f"lidarnn_fuzz_formats_{os.getpid()}")


def one(data: bytes) -> None:
    if not data:
        return
    path = PATH + SUFFIX[data[0] % len(SUFFIX)]
    with open(path, "wb") as f:
        f.write(data[1:])
    try:
        formats.read_points(path)
    except (ValueError, OSError):
        pass


def replay(paths) -> int:
    """Every file (or every file in each folder) once, outside libFuzzer, which ends the process
    without Python's exit hooks: `make fuzz-coverage` measures line coverage this way."""
    n = 0
    for p in paths:
        files = sorted(os.path.join(p, f) for f in os.listdir(p)) if os.path.isdir(p) else [p]
        for f in files:
            with open(f, "rb") as fh:
                one(fh.read())
            n += 1
    print(f"replayed {n} inputs")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--replay":
        sys.exit(replay(sys.argv[2:]))
    atheris.Setup(sys.argv, one)
    atheris.Fuzz()
