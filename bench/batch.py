#!/usr/bin/env python3
"""Recordings per minute of ``lidarnn.batch.run`` on a local Ray with 1 and 2 workers, and what a
recording costs there beyond the odometry itself.

Simulated RS-16 recordings (16 x 1800, 10 Hz, 4 m/s, 0-10 deg/s, different seeds) on local disk. Each
round runs, in turn: every recording in this process as ``lidarnn odometry`` registers it (the
same function, one thread: the odometry alone), every recording as its own ``lidarnn odometry``
process (what a shell loop over the recordings costs), and ``batch.run`` with 1 and with 2
workers (one thread a recording), each starting and stopping its own local Ray. Ray's start is
timed apart; the rates count the time after it. Two processes started together, each the
odometry of half the recordings, measure what two independent jobs get from the machine (the
ceiling of 2 workers: a shared VM's second core is not a free one). The overhead a recording is the 1-worker
batch's time after Ray's start, over the recordings, less the odometry's own time a recording.

    PYTHONPATH=python .venv/bin/python bench/batch.py [--recordings 24] [--frames 50] [--rounds 3]
        [-o bench/results/batch.json]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lidarnn import batch
from lidarnn.bench import machine, write_json
from lidarnn.sim import simulate


def make_recordings(folder: Path, n: int, frames: int) -> list[Path]:
    paths = []
    for i in range(n):
        p = folder / f"drive{i:02d}.pcap"
        # 4 m/s: the simulated street is finite, and 50 frames stay inside it
        simulate(p, frames=frames, seed=100 + i, speed_mps=4.0, yaw_rate_dps=5.0 * (i % 3))
        paths.append(p)
    return paths


def in_process(paths: list[Path]) -> float:
    """Seconds for every recording's odometry in this process, as ``lidarnn odometry`` runs it."""
    from lidarnn.cli.odometry import open_input, register

    cfg = batch.batch_config(None)  # the batch's config: the defaults, one thread
    t0 = time.perf_counter()
    for p in paths:
        source, options = open_input(str(p), cfg)
        r = register(source, options, cfg)
        assert r.results, p
    return time.perf_counter() - t0


def processes(paths: list[Path], tmp: Path) -> float:
    """Seconds for one ``lidarnn odometry`` process a recording, one after another."""
    t0 = time.perf_counter()
    for p in paths:
        subprocess.run(
            [sys.executable, "-m", "lidarnn", "odometry", str(p), "-o", str(tmp / "x.tum")]
            + ["--threads", "1"],
            check=True,
            capture_output=True,
        )
    return time.perf_counter() - t0


def _timed_half(paths, barrier, results) -> None:
    in_process(paths[:1])  # imports and the first frame's allocations, before the start
    barrier.wait()
    results.put(in_process(paths))


def two_at_once(paths: list[Path]) -> float:
    """Seconds for the recordings' odometry split between two processes started together (each
    as ``in_process``, timed from a shared start): what two independent jobs get from this
    machine, the ceiling of two workers."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    halves = [paths[0::2], paths[1::2]]
    procs = [ctx.Process(target=_timed_half, args=(h, barrier, results)) for h in halves]
    for p in procs:
        p.start()
    times = [results.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    return max(times)


def batched(paths: list[Path], out: Path, workers: int) -> dict:
    s = batch.run(paths, out, workers=workers)
    assert s["ok"] == len(paths), s["failed"]
    return {"wall_s": s["wall_s"], "ray_start_s": s["ray_start_s"], "frames": s["frames"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=24)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("-o", "--output", help="JSON file to write (bench/report.py renders it)")
    a = ap.parse_args(argv)
    runs: dict[str, list] = {
        "in_process": [],
        "two_at_once": [],
        "processes": [],
        "workers_1": [],
        "workers_2": [],
    }
    with tempfile.TemporaryDirectory(prefix="lidarnn-bench-batch-") as tmp:
        tmp = Path(tmp)
        paths = make_recordings(tmp, a.recordings, a.frames)
        in_process(paths[:1])  # imports and first allocations, as each half gets them
        for k in range(a.rounds):
            runs["in_process"].append(in_process(paths))
            runs["two_at_once"].append(two_at_once(paths))
            runs["processes"].append(processes(paths, tmp))
            for w in (1, 2):
                runs[f"workers_{w}"].append(batched(paths, tmp / f"out{k}_{w}", w))
            print(f"round {k + 1} of {a.rounds} done", file=sys.stderr)
    n = a.recordings
    odometry_s = float(np.median(runs["in_process"]))
    doc = {
        "machine": machine(),
        "recordings": n,
        "frames_per_recording": a.frames,
        "frame_points": 16 * 1800,
        "rounds": a.rounds,
        "cpus": os.cpu_count(),
        "odometry_s_per_recording": odometry_s / n,
        "process_s_per_recording": float(np.median(runs["processes"])) / n,
        "runs": runs,
    }
    for w in (1, 2):
        after = [r["wall_s"] - r["ray_start_s"] for r in runs[f"workers_{w}"]]
        doc[f"workers_{w}"] = {
            "recordings_per_min": 60 * n / float(np.median(after)),
            "after_start_s": float(np.median(after)),
            "ray_start_s": float(np.median([r["ray_start_s"] for r in runs[f"workers_{w}"]])),
            "wall_s": float(np.median([r["wall_s"] for r in runs[f"workers_{w}"]])),
        }
    doc["speedup_2_over_1"] = (
        doc["workers_2"]["recordings_per_min"] / doc["workers_1"]["recordings_per_min"]
    )
    doc["two_at_once_speedup"] = odometry_s / float(np.median(runs["two_at_once"]))
    doc["overhead_s_per_recording"] = doc["workers_1"]["after_start_s"] / n - odometry_s / n
    write_json(doc, a.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
