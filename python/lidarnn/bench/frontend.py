"""``lidarnn bench convert`` and ``lidarnn bench decode``: medians over repetitions, peers measured
in the same run.

convert: the conversion kernels (float and fixed-point) in C++ on one core, against the same
         formula vectorised with numpy (the peer a Python user would write).
decode:  pcap file -> organized frames through ``lidarnn.open``, against reading the same packets
         with libpcap alone (the floor: what a decoder cannot go below).
"""

from __future__ import annotations

import os
import tempfile
import time
from statistics import median

import numpy as np

from .. import _core
from .results import machine

_FACTORY_RS16 = [
    -14.9994,
    -12.9766,
    -10.9894,
    -8.9750,
    -6.9734,
    -4.9900,
    -2.9946,
    -0.9918,
    14.9860,
    12.9630,
    10.9756,
    8.9960,
    6.9945,
    5.0113,
    2.9803,
    1.0133,
]
_CAL = {
    "vertical_deg": _FACTORY_RS16,
    "horizontal_deg": [0.0] * 16,
    "distance_resolution_m": 0.005,
    "rx_m": 0.03825,
    "rz_m": 0.0,
}


def _numpy_convert(raw, chan, az, cw, sw, cos_t, sin_t, rx):
    r = raw.astype(np.float32)
    rxy = r * cw[chan]
    c, s = cos_t[az], sin_t[az]
    return np.stack([rxy * c + rx * c, -(rxy * s) - rx * s, r * sw[chan]], axis=1)


def bench_convert(seconds: float = 1.0) -> list[dict]:
    rows = []
    columns = 1800
    n = 16 * columns
    for path in ("float", "fixed"):
        _core.bench_convert(path, _CAL, 3, columns)  # warm-up
        reps = max(5, int(seconds * 40))
        rates = _core.bench_convert(path, _CAL, reps, columns)
        rows.append(
            {
                "bench": "convert",
                "engine": f"lidarnn {path}",
                "library": "lidarnn",
                "threads": 1,
                "frame_points": n,
                "repetitions": reps,
                "points_per_s_median": median(rates),
                "points_per_s_min": min(rates),
                "points_per_s_max": max(rates),
            }
        )
    # peer: numpy, same inputs and formula (float32)
    rng = np.random.default_rng(12345)
    raw = rng.integers(80, 24080, n).astype(np.uint16)
    chan = np.tile(np.arange(16, dtype=np.uint8), columns)
    az = (np.repeat(np.arange(columns), 16) * 36000 // columns).astype(np.int64)
    w = np.radians(np.asarray(_FACTORY_RS16))
    cw = (0.005 * np.cos(w)).astype(np.float32)
    sw = (0.005 * np.sin(w)).astype(np.float32)
    th = np.radians(np.arange(36000) * 0.01)
    cos_t, sin_t = np.cos(th).astype(np.float32), np.sin(th).astype(np.float32)
    rates = []
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end or len(rates) < 5:
        t0 = time.perf_counter()
        _numpy_convert(raw, chan, az, cw, sw, cos_t, sin_t, np.float32(0.03825))
        rates.append(n / (time.perf_counter() - t0))
    rows.append(
        {
            "bench": "convert",
            "engine": "numpy float32",
            "library": f"numpy {np.__version__}",
            "threads": 1,
            "frame_points": n,
            "repetitions": len(rates),
            "points_per_s_median": median(rates),
            "points_per_s_min": min(rates),
            "points_per_s_max": max(rates),
        }
    )
    base = rows[-1]["points_per_s_median"]
    for r in rows:
        r["ratio_vs_numpy"] = r["points_per_s_median"] / base
    return rows


def bench_decode(input: str | None = None, seconds: float = 1.0) -> list[dict]:
    from ..io import Stream
    from ..sim import simulate

    label = None
    with tempfile.TemporaryDirectory() as tmp:
        if input is None:
            input = os.path.join(tmp, "bench.pcap")
            simulate(input, frames=20, speed_mps=5.0, seed=3)
            label = "simulated RS-16, 20 frames"
        size_mb = os.path.getsize(input) / 1e6
        decode, floor = [], []
        points = packets = 0
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end or len(decode) < 3:
            t0 = time.perf_counter()
            s = Stream(input)
            n = sum(f.num_valid + (f.second.num_valid if f.second is not None else 0) for f in s)
            decode.append(time.perf_counter() - t0)
            points, packets = n, s.stats().get("data_packets", 0)
            t0 = time.perf_counter()
            _core.count_packets(input)
            floor.append(time.perf_counter() - t0)
    row = {
        "bench": "decode",
        "engine": "lidarnn.open (pcap -> frames)",
        "library": "lidarnn",
        "threads": 1,
        "input": label or os.path.basename(input),
        "input_mb": round(size_mb, 2),
        "packets": packets,
        "points": points,
        "repetitions": len(decode),
        "seconds_median": median(decode),
        "points_per_s_median": points / median(decode),
        "packets_per_s_median": packets / median(decode),
    }
    peer = {
        "bench": "decode",
        "engine": "libpcap read only (floor)",
        "library": "libpcap",
        "threads": 1,
        "input": row["input"],
        "input_mb": row["input_mb"],
        "packets": packets,
        "repetitions": len(floor),
        "seconds_median": median(floor),
        "packets_per_s_median": packets / median(floor),
    }
    row["ratio_vs_floor"] = median(decode) / median(floor)
    return [row, peer]


def run(what: str, input: str | None = None, seconds: float = 1.0) -> list[dict]:
    if what == "convert":
        rows = bench_convert(seconds)
    elif what == "decode":
        rows = bench_decode(input, seconds)
    else:
        raise ValueError(f"unknown benchmark {what!r}")
    m = machine()
    for r in rows:
        r["machine"] = m
    return rows


def print_table(rows: list[dict]) -> None:
    """The headline columns; ``--json`` gives every field."""
    from .._console import console
    from rich.table import Table

    wanted = [
        "engine",
        "library",
        "threads",
        "frame_points",
        "points",
        "packets",
        "points_per_s_median",
        "packets_per_s_median",
        "seconds_median",
    ]
    cols = [c for c in wanted if any(c in r for r in rows)]
    cols += sorted({k for r in rows for k in r if k.startswith("ratio_")})
    t = Table(title=f"lidarnn bench {rows[0]['bench']} (medians)")
    for c in cols:
        t.add_column(c)
    for r in rows:
        t.add_row(
            *[(f"{r[c]:.4g}" if isinstance(r.get(c), float) else str(r.get(c, ""))) for c in cols]
        )
    console().print(t)
