#!/usr/bin/env python3
"""atheris (libFuzzer for Python) target: ROS 2 bags through lidarnn.open, every frame read.
Input: byte 0 picks the storage (bit 0: sqlite3 .db3 or MCAP) and what is opened (bit 1: the
bag folder or the storage file); bytes 1-2 (little-endian) the length of the metadata.yaml that
follows; the rest is the storage file. Bad bags must end in lidarnn.Error (a ValueError) or
OSError, or be read with counted warnings; nothing else.

    python fuzz/fuzz_bag.py build/fuzz/seeds/fuzz_bag -runs=1000 -max_len=65536
"""

import os
import shutil
import struct
import tempfile

import atheris
import atheris_main
import numpy  # noqa: F401 - imported first so that only the bag reading is instrumented

with atheris.instrument_imports():
    import lidarnn
    from lidarnn import bag as _bag  # noqa: F401 - instrumented with the reader it drives
    import rosbags.rosbag2  # noqa: F401 - the storage readers lidarnn wraps
    import rosbags.serde  # noqa: F401

DIR = os.path.join(tempfile.gettempdir(), f"lidarnn_fuzz_bag_{os.getpid()}")
STORAGE = [("sqlite3", ".db3"), ("mcap", ".mcap")]


def split(data: bytes):
    """(storage index, open the file instead of the folder, metadata.yaml, storage bytes)."""
    if len(data) < 3:
        return None
    n = struct.unpack_from("<H", data, 1)[0]
    return data[0] & 1, bool(data[0] & 2), data[3 : 3 + n], data[3 + n :]


def one(data: bytes) -> None:
    parts = split(data)
    if parts is None:
        return
    kind, open_file, meta, storage = parts
    shutil.rmtree(DIR, ignore_errors=True)
    os.makedirs(DIR)
    name = "bag_0" + STORAGE[kind][1]
    with open(os.path.join(DIR, "metadata.yaml"), "wb") as f:
        f.write(meta)
    with open(os.path.join(DIR, name), "wb") as f:
        f.write(storage)
    try:
        s = lidarnn.open(os.path.join(DIR, name) if open_file else DIR)
        for _ in s:
            pass
        s.stats()
    except (ValueError, OSError):
        pass


if __name__ == "__main__":
    atheris_main.main(one)
