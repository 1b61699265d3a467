#!/usr/bin/env python3
"""atheris (libFuzzer for Python) target: a folder of 1-3 scan files through lidarnn.open (a
lidarnn.sequence.CloudStream), every frame read, then stats() and info().
Input: byte 0 holds the scan count (1 + bits 0-1, at most 3), the scans' names (bits 2-3: 0
indices 000000.., 1 stamps in seconds 1700000000.100000000.., 2 in nanoseconds, 3 twenty-digit
numbers past int64 nanoseconds) and whether a times.txt comes first (bit 4); then per file
[u8 suffix: .bin .pcd .ply .npy, ignored for times.txt][u32 little-endian length][bytes], the
last file cut at the input's end. Bad folders must end in lidarnn.Error (a ValueError) or
OSError; a bad scan costs that scan (bad_clouds); every frame accounts for its points (placed +
invalid + dropped = in); no float becomes an integer it does not fit (numpy's "invalid value
encountered in cast" is an error here).

    python fuzz/fuzz_sequence.py build/fuzz/seeds/fuzz_sequence -runs=1000 -max_len=300000
"""

import os
import shutil
import struct
import tempfile

import warnings

import atheris
import atheris_main
import numpy  # noqa: F401 - imported first so that only lidarnn's reading is instrumented

with atheris.instrument_imports(include=["lidarnn"]):
    import lidarnn
    from lidarnn import formats, sequence  # noqa: F401 - instrumented with the stream they drive

# a float cast to an integer type that cannot hold it (NaN, inf, out of range) makes garbage
# numbers silently (numpy only warns): a finding in the modules under test, as an exception
# would be (their float-to-float casts, where a signalling NaN warns the same, are quieted)
warnings.filterwarnings(
    "error", "invalid value encountered in cast", RuntimeWarning, r"lidarnn\.(sequence|pointcloud2)"
)

# the scans' folder in a folder of its own: a times.txt beside it would be read too
TOP = os.path.join(tempfile.gettempdir(), f"lidarnn_fuzz_sequence_{os.getpid()}")
DIR = os.path.join(TOP, "scans")
SUFFIXES = (".bin", ".pcd", ".ply", ".npy")
START_NS, STEP_NS = 1_700_000_000_000_000_000, 100_000_000


def scan_name(naming: int, i: int) -> str:
    stamp_ns = START_NS + i * STEP_NS
    if naming == 1:
        return f"{stamp_ns // 10**9}.{stamp_ns % 10**9:09d}"
    if naming == 2:
        return str(stamp_ns)
    if naming == 3:
        return str(99_999_999_999_999_999_990 + i)
    return f"{i:06d}"


def split(data: bytes):
    """(naming, times.txt bytes or None, [(suffix, bytes)]) of an input, None if it holds no
    scan."""
    if not data:
        return None
    count, naming, times = 1 + min(data[0] & 3, 2), (data[0] >> 2) & 3, bool(data[0] & 16)
    files, pos = [], 1
    for _ in range(count + times):
        if pos + 5 > len(data):
            break
        suffix = SUFFIXES[data[pos] % len(SUFFIXES)]
        n = struct.unpack_from("<I", data, pos + 1)[0]
        files.append((suffix, data[pos + 5 : pos + 5 + n]))
        pos += 5 + n
    times_txt = files.pop(0)[1] if times and files else None
    return (naming, times_txt, files) if files else None


def check(stream, frames: list, scans: int) -> None:
    """Every frame's counters add up, and the stream's sum them; every scan is a frame or a
    counted bad cloud."""
    for f in frames:
        atheris_main.check_frame_counters(f)
    st = stream.stats()
    if st["frames"] != len(frames) or st["frames"] + st["bad_clouds"] != scans:
        raise AssertionError(f"{scans} scans, {len(frames)} frames, stats {st}")
    for k in ("points_in", "points_invalid", "points_dropped"):
        if st[k] != sum(f.meta[k] for f in frames):
            raise AssertionError(f"stats {k} {st[k]} is not the frames' sum")
    if st["points"] != sum(f.num_valid for f in frames):
        raise AssertionError(f"stats points {st['points']} is not the frames' sum")


def one(data: bytes) -> None:
    parts = split(data)
    if parts is None:
        return
    naming, times_txt, files = parts
    shutil.rmtree(TOP, ignore_errors=True)
    os.makedirs(DIR)
    if times_txt is not None:
        with open(os.path.join(DIR, "times.txt"), "wb") as f:
            f.write(times_txt)
    names = set()
    for i, (suffix, blob) in enumerate(files):
        name = scan_name(naming, i) + suffix
        names.add(name)
        with open(os.path.join(DIR, name), "wb") as f:
            f.write(blob)
    try:
        stream = lidarnn.open(DIR)
        frames = list(stream)
        stream.info()
    except (ValueError, OSError):
        return
    check(stream, frames, len(names))


if __name__ == "__main__":
    atheris_main.main(one)
