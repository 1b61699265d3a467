#!/usr/bin/env python3
"""atheris (libFuzzer for Python) target: the PCD / PLY / KITTI .bin / .npy / .npz readers.
Byte 0 picks the format; the rest is the file. Bad files must raise ValueError (lidarnn.Error
is one) or OSError, nothing else.

    python fuzz/fuzz_formats.py build/fuzz/seeds/fuzz_formats -runs=1000000
"""

import os
import tempfile

import atheris
import atheris_main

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


if __name__ == "__main__":
    atheris_main.main(one)
