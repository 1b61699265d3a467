#!/usr/bin/env python3
"""Front-end benchmarks: conversion kernels and capture -> frames, written as one
JSON file. Usage: .venv/bin/python bench/frontend.py [-o bench/results/frontend.json]

The same rows as `lidarnn bench convert --json` and `lidarnn bench decode --json` (one row per
engine, medians over repetitions, peers in the same run), plus decoding of every real capture
in the data folder (points/s per core for each sensor), and of the Ouster captures against
ouster-sdk's own pcap reader + XYZLut (bench/ouster_peer.py, in ouster-sdk's venv
build/venv-ouster: `make ouster-oracle` makes it), the two alternating in the same run."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # numpy BLAS threads spin on the 2 cores

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from lidarnn import bench

REAL = [  # (sensor, capture relative to the data folder)
    ("helios5515", "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap"),
    ("vlp16", "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap"),
    ("vlp16 dual", "velodyne-vlp16-dual-nebula/vlp16_dual_4frames_DERIVED_from_rosbag.pcap"),
    ("hdl32e", "velodyne-hdl32e-veloview/monterey-first-100-packets.pcap"),
    ("vlp32c", "velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap"),
]


OUSTER = [  # (sensor, capture; its metadata beside it)
    ("ouster OS-0-32 dual", "ouster-sdk-pcaps/OS-0-32-U1_v2.2.0_1024x10.pcap"),
    ("ouster OS-1-32 legacy", "ouster-sdk-pcaps/OS-1-32-G_v2.1.1_1024x10.pcap"),
    ("ouster OS-2-128", "ouster-sdk-pcaps/OS-2-128-U1_v2.3.0_1024x10.pcap"),
]
OUSTER_PYTHON = Path(__file__).resolve().parents[1] / "build" / "venv-ouster" / "bin" / "python"


def repeat_ouster_capture(src: Path, out: Path, copies: int) -> Path:
    """`src`'s frame `copies` times (the shared captures hold one each: the sensor stood still),
    frame ids and column times advanced by a revolution each time, the metadata beside it: a
    capture of many frames that ouster-sdk and lidarnn both read."""
    import struct

    meta = json.loads(src.with_suffix(".json").read_text())
    fmt = meta.get("lidar_data_format", meta.get("data_format"))
    profile = fmt.get("udp_profile_lidar", "LEGACY")
    beams, per_packet = fmt["pixels_per_column"], fmt["columns_per_packet"]
    legacy, fusa = profile == "LEGACY", profile.startswith("FUSA")
    pixel = {"LEGACY": 12, "RNG19_RFL8_SIG16_NIR16": 12, "RNG19_RFL8_SIG16_NIR16_DUAL": 16}.get(
        profile, 8 if fusa else 4
    )
    col_bytes = (16 + 4 if legacy else 12) + beams * pixel
    head = 0 if legacy else 32
    period_ns = int(
        1e9 / float(meta.get("lidar_mode", fmt.get("lidar_mode", "1024x10")).split("x")[1])
    )
    data = src.read_bytes()
    records, off = [], 24
    while off + 16 <= len(data):
        incl = struct.unpack_from("<I", data, off + 8)[0]
        records.append(bytearray(data[off : off + 16 + incl]))
        off += 16 + incl
    body = bytearray(data[:24])
    # the record stamps' unit, from the file's magic: microseconds (classic) or nanoseconds
    micro = struct.unpack_from("<I", data, 0)[0] == 0xA1B2C3D4
    step, scale = (period_ns // 1000, 1_000_000) if micro else (period_ns, 1_000_000_000)
    for k in range(copies):
        for rec in records:
            r = bytearray(rec)
            sec, sub = struct.unpack_from("<II", r, 0)
            t = sec * scale + sub + k * step
            struct.pack_into("<II", r, 0, t // scale, t % scale)
            ihl = (r[16 + 14] & 15) * 4
            udp = 16 + 14 + ihl
            struct.pack_into(">H", r, udp + 6, 0)  # no UDP checksum
            p = udp + 8
            if struct.unpack_from(">H", r, udp + 2)[0] == 7502 and len(r) - p > 64:
                if not legacy:
                    at, n = (p + 4, 4) if fusa else (p + 2, 2)
                    fid = int.from_bytes(r[at : at + n], "little") + k
                    r[at : at + n] = (fid % (1 << (8 * n))).to_bytes(n, "little")
                for c in range(per_packet):
                    col = p + head + c * col_bytes
                    ts = struct.unpack_from("<Q", r, col)[0] + k * period_ns
                    struct.pack_into("<Q", r, col, ts)
                    if legacy:
                        fid = (struct.unpack_from("<H", r, col + 10)[0] + k) & 0xFFFF
                        struct.pack_into("<H", r, col + 10, fid)
            body += r
    out.write_bytes(bytes(body))
    out.with_suffix(".json").write_text(json.dumps(meta))
    return out


def ouster_rows(pcap: Path, sensor: str, reps: int, min_seconds: float) -> list[dict]:
    """lidarnn.open against ouster-sdk on one capture: `reps` alternating repetitions, each of
    as many passes over the capture as take lidarnn `min_seconds`."""
    import subprocess
    import time
    from statistics import median

    from lidarnn.io import Stream

    def ours(passes: int) -> tuple[float, int]:
        t0, n = time.perf_counter(), 0
        for _ in range(passes):
            for f in Stream(pcap):
                n += f.num_valid + (f.second.num_valid if f.second is not None else 0)
        return time.perf_counter() - t0, n

    passes = 1
    while ours(passes)[0] < min_seconds:
        passes *= 2
    peer = subprocess.Popen(
        [
            str(OUSTER_PYTHON),
            str(Path(__file__).with_name("ouster_peer.py")),
            str(pcap),
            str(pcap.with_suffix(".json")),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    mine, theirs = [], []
    for _ in range(reps):  # A B A B ...
        mine.append(ours(passes))
        peer.stdin.write(f"{passes}\n")
        peer.stdin.flush()
        theirs.append(json.loads(peer.stdout.readline()))
    peer.stdin.close()
    peer.wait()
    t_ours = median(t for t, _ in mine)
    t_peer = median(r["seconds"] for r in theirs)
    common = {
        "bench": "decode",
        "threads": 1,
        "sensor": sensor,
        "input": pcap.name,
        "passes": passes,
        "repetitions": reps,
    }
    row = common | {
        "engine": "lidarnn.open (pcap -> frames)",
        "library": "lidarnn",
        "points": mine[0][1],
        "seconds_median": t_ours,
        "points_per_s_median": mine[0][1] / t_ours,
    }
    other = common | {
        "engine": "ouster-sdk open_source + XYZLut",
        "library": f"ouster-sdk {theirs[0]['version']}",
        "points": theirs[0]["points"],
        "seconds_median": t_peer,
        "points_per_s_median": theirs[0]["points"] / t_peer,
    }
    row["ratio_vs_ouster_sdk"] = row["points_per_s_median"] / other["points_per_s_median"]
    return [row, other]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-o", "--output", help="JSON file (default: stdout)")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--reps", type=int, default=7, help="Ouster rows: alternating repetitions")
    ap.add_argument(
        "--frames", type=int, default=20, help="Ouster rows: the capture's frame repeated so often"
    )
    a = ap.parse_args()
    rows = bench.run("convert", seconds=a.seconds) + bench.run("decode", seconds=a.seconds)
    data = Path(
        os.environ.get(
            "LIDARNN_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"
        )
    )
    for sensor, rel in REAL:
        if (data / rel).exists():
            for r in bench.run("decode", input=str(data / rel), seconds=a.seconds)[:1]:
                r["sensor"] = sensor
                rows.append(r)
        else:
            print(f"skipped {sensor}: {data / rel} not found", file=sys.stderr)
    for sensor, rel in OUSTER:
        if not (data / rel).exists() or not OUSTER_PYTHON.exists():
            print(f"skipped {sensor}: {data / rel} or {OUSTER_PYTHON} not found", file=sys.stderr)
            continue
        with tempfile.TemporaryDirectory() as tmp:
            many = repeat_ouster_capture(data / rel, Path(tmp) / "capture.pcap", a.frames)
            for r in ouster_rows(many, sensor, a.reps, a.seconds / a.reps):
                rows.append(r | {"machine": rows[0]["machine"], "frames": a.frames})
    text = json.dumps(rows, indent=2)
    if a.output:
        Path(a.output).parent.mkdir(parents=True, exist_ok=True)
        Path(a.output).write_text(text + "\n")
    else:
        print(text)
    bench.print_table([r for r in rows if r["bench"] == "decode"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
