#!/usr/bin/env python3
"""The exact engine's build + query time against the order of its queries.

One simulated 16 x 900 frame (14,400 cells) moved by its pose, against the 5 frames before it,
queried through the Python API as a user calls it (``NearestNeighbors(frames, poses).query(q)``,
one thread), in three orders of the same points: ring-major (the Frame arrays' order), firing
order (column-major: every ring of one column, then the next column, as packets deliver them)
and a random permutation (fixed seed). The orders are timed alternately, --reps rounds; the
medians and their ratios to ring-major are printed, and every order's answers, un-permuted,
must equal ring-major's bit for bit (sq_dist_m2, base, index, found).

    PYTHONPATH=python .venv/bin/python bench/query_order.py [--reps 7] [--columns 900] [-o JSON]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from lidarnn.bench import machine, write_json
from lidarnn.bench.nn import workload_sim
from lidarnn.nn import NearestNeighbors


def orders(frame, seed: int = 1) -> dict[str, np.ndarray]:
    """Permutations of the frame's valid points (ring-major, as ``points()`` returns them)."""
    valid = np.asarray(frame.valid)
    rank = np.full(valid.shape, -1, dtype=np.int64)
    rank[valid] = np.arange(int(valid.sum()))
    firing = rank.T[valid.T]  # column by column, the rings of each in order
    rng = np.random.default_rng(seed)
    n = int(valid.sum())
    return {"ring-major": np.arange(n), "firing": firing, "random": rng.permutation(n)}


def build_and_query(frames, poses, q, threads: int):
    t0 = time.perf_counter()
    res = NearestNeighbors(frames, poses, engine="exact", threads=threads).query(q)
    return (time.perf_counter() - t0) * 1e3, res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--columns", type=int, default=900, choices=(900, 1800))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("-o", "--output", help="JSON file to write (bench/report.py renders it)")
    args = ap.parse_args(argv)

    w = workload_sim(args.columns)
    frames, poses = w["frames"], w["poses"]
    qf, T = frames[5], poses[5]
    pts = qf.points().astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    perms = orders(qf)
    queries = {name: np.ascontiguousarray(pts[p]) for name, p in perms.items()}
    times: dict[str, list[float]] = {name: [] for name in perms}
    answers = {}
    for _ in range(args.reps):
        for name, q in queries.items():
            ms, res = build_and_query(frames[:5], poses[:5], q, args.threads)
            times[name].append(ms)
            answers[name] = res
    ref = answers["ring-major"]
    bad = 0
    for name, p in perms.items():
        r = answers[name]
        inv = np.empty_like(p)
        inv[p] = np.arange(len(p))
        for field in ("sq_dist_m2", "base", "index", "found"):
            same = np.array_equal(
                np.asarray(getattr(r, field))[inv], np.asarray(getattr(ref, field))
            )
            if not same:
                print(f"{name}: {field} differs from ring-major", file=sys.stderr)
                bad += 1
    print(f"{w['name']}: {len(pts)} queries, 5 bases, threads={args.threads}, {args.reps} rounds")
    base = float(np.median(times["ring-major"]))
    for name in perms:
        med = float(np.median(times[name]))
        print(
            f"  {name:<11} build + query median {med:6.2f} ms (min {min(times[name]):6.2f})"
            f"  {med / base:4.2f}x ring-major"
        )
    print("answers identical in every order" if bad == 0 else f"{bad} fields differ")
    if args.output:
        doc = {
            "machine": machine(),
            "workload": w["name"],
            "queries": len(pts),
            "threads": args.threads,
            "reps": args.reps,
            "orders": {
                name: {
                    "median_ms": float(np.median(times[name])),
                    "min_ms": float(min(times[name])),
                    "x_ring_major": float(np.median(times[name])) / base,
                }
                for name in perms
            },
            "answers_identical": bad == 0,
        }
        write_json(doc, args.output)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
