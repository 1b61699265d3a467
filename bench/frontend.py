#!/usr/bin/env python3
"""Front-end benchmarks: conversion kernels and capture -> frames, written as one
JSON file. Usage: .venv/bin/python bench/frontend.py [-o bench/results/frontend.json]

The same rows as `lidarnn bench convert --json` and `lidarnn bench decode --json` (one row per
engine, medians over repetitions, peers in the same run), plus decoding of every real capture
in the data folder (points/s per core for each sensor)."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # numpy BLAS threads spin on the 2 cores

import argparse
import json
import os
import sys
from pathlib import Path

from lidarnn import bench

REAL = [  # (sensor, capture relative to the data folder)
    ("helios5515", "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap"),
    ("vlp16", "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap"),
    ("vlp16 dual", "velodyne-vlp16-dual-nebula/vlp16_dual_4frames_DERIVED_from_rosbag.pcap"),
    ("hdl32e", "velodyne-hdl32e-veloview/monterey-first-100-packets.pcap"),
    ("vlp32c", "velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap"),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-o", "--output", help="JSON file (default: stdout)")
    ap.add_argument("--seconds", type=float, default=2.0)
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
