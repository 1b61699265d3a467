"""``lidarnn bench``: conversion kernels, decoding and the NN engines on this machine."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._common import EXIT_OK, Progress
from .options import Renamed


def cmd_bench(a: argparse.Namespace) -> int:
    from .. import bench

    if a.what == "nn":
        return _bench_nn(a)
    rows = bench.run(a.what, input=a.input, seconds=a.seconds)
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        bench.print_table(rows)
    return EXIT_OK


def _bench_nn(a: argparse.Namespace) -> int:
    from .. import bench, bench_nn

    workloads = []
    for cols in (
        [900, 1800] if a.frame_points == "both" else [900 if a.frame_points == "14400" else 1800]
    ):
        if a.source in ("sim", "all"):
            workloads.append(bench_nn.workload_sim(cols))
    if a.source in ("real", "all"):
        workloads += bench_nn.real_workloads()
    rows, tables = [], []
    threads = tuple(sorted({1, a.threads}))
    done = lambda: len(tables) / len(workloads)  # noqa: E731
    with Progress("bench nn", "workloads", fraction=done, every_s=0.0, rate=False) as prog:
        for w in workloads:
            r, stats = bench_nn.run_workload(
                w, reps=a.reps, threads=threads, peers=not a.no_peers, max_distance=a.max_distance_m
            )
            rows += r
            rows += bench_nn.icp_measured(w, reps=a.reps, peers=not a.no_peers)
            if a.plot:
                path = Path(a.plot)
                out = path.with_name(f"{path.stem}_{len(tables)}{path.suffix}")
                bench_nn.plot_histogram(stats, str(out), w["name"])
            tables.append(w["name"])
            prog.advance()
    peak = bench_nn.brute_peak()
    m = {**bench.machine(), "brute_peak_pairs_per_s": peak["pairs_per_s_median"]}
    for r in rows:
        r["machine"] = m
    icp = bench_nn.icp_iterations(rows)  # derived from the rows: build + i * query
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        bench_nn.print_table(rows, icp)
        print(
            f"brute-force ceiling (its inner loop in L1, 1 thread): "
            f"{peak['pairs_per_s_median']:.3g} pairs/s"
        )
    return EXIT_OK


def add_parser(sub) -> None:
    s = sub.add_parser(
        "bench",
        help="benchmarks (conversion kernels, decoding, NN engines)",
        description="Measure kernels, decoders and NN engines on this machine, "
        "peers in the same run.",
    )
    s.add_argument("what", choices=["convert", "decode", "nn"])
    s.add_argument(
        "--frame-points",
        choices=["14400", "28800", "both"],
        default="both",
        help="nn: query frame size (16 x 900 or 16 x 1800)",
    )
    s.add_argument(
        "--source",
        choices=["sim", "real", "all"],
        default="all",
        help="nn: simulated drive, real captures moved by known motions, or both",
    )
    s.add_argument("--reps", type=int, default=5, help="nn: repetitions (medians and min)")
    s.add_argument("--threads", type=int, default=2, help="nn: also measure with this many")
    s.add_argument("--max-distance-m", type=float, help="nn: cut-off, m")
    s.add_argument(
        "--max-distance", type=float, dest="max_distance_m", action=Renamed, help=argparse.SUPPRESS
    )
    s.add_argument("--no-peers", action="store_true", help="nn: lidarnn engines only")
    s.add_argument("--plot", help="nn: histogram of computations per query (PNG, one per workload)")
    s.add_argument("--input", help="capture for 'decode' (default: a simulated one)")
    s.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    s.add_argument("--json", action="store_true", help="print a JSON list of rows")
    s.set_defaults(func=cmd_bench)
