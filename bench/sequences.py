#!/usr/bin/env python3
"""Odometry on point-cloud sequences against exact poses, KISS-ICP in the same run.

Simulated 16/32/64/128-beam drives written as KITTI folders (laser order, no ring field) and as
PointCloud2 bags (velodyne_pointcloud layout, firing order, ring and time), an RS-16 capture
(pcap, 16 x 1800 cells a frame; ``lidarnn simulate``), and the real garage HDL-32 PCD folder
(static). Each side reads the files itself; frame rate = frames / wall time of the whole run:
  * lidarnn as its users call it: ``pipeline.run(path)`` (what ``lidarnn odometry PATH`` runs):
    reading, organizing onto the sequence grid, deskew, matching; ``threads`` 1 (one thread
    reads and matches each frame in turn) and 2 (a reader thread reads and organizes the next
    frames while the match runs on two threads), in alternating runs (1, 2, 1, 2, ...: --reps of
    each, the median frame rate reported, every run's in fps_runs); the per-stage split is in
    the row (decode = reading + organizing);
  * KISS-ICP's own pipeline parts: its dataloader (``GenericDataset`` for folders,
    ``RosbagDataset`` for bags) and ``KissICP`` with its default config (``load_config(None)``)
    on one thread and on every core (its default).
Accuracy: evo-style APE (rmse after SE(3) alignment) and RPE per frame (lidarnn.evaluation).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/sequences.py -o bench/results/sequences.json

On a machine with other work running the 2-thread rows show less than the cores give (their
second thread waits for a core): run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lidarnn import bench, evaluation, pipeline, pointcloud2, sim

BEAMS = ["vlp16", "hdl32", "hdl64", "os128"]


def _data_dir() -> Path:
    return Path(
        os.environ.get("LIDARNN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
    )


def make_kitti(tmp: Path, beams: str, frames: int, **drive) -> tuple[Path, tuple]:
    out = tmp / f"kitti_{beams}"
    r = sim.simulate_sequence(out, format="kitti", beams=beams, frames=frames, **drive)
    stamps, poses = evaluation.read_tum(r["tum"])
    return out / "velodyne", (stamps - stamps[0], poses)  # times.txt counts from the first scan


def make_bag(tmp: Path, beams: str, frames: int, **drive) -> tuple[Path, tuple]:
    """A PointCloud2 bag of the same drive in velodyne_pointcloud's layout (firing order)."""
    r = sim.simulate_clouds(beams=beams, frames=frames, order="firing", **drive)
    clouds = []
    for f in r["frames"]:
        rel = ((f["stamp_ns"] - f["start_ns"]) * 1e-9).astype(np.float32)
        clouds.append(
            (
                int(f["start_ns"]),
                f["xyz"],
                {
                    "intensity": f["intensity"].astype(np.float32),
                    "ring": f["ring"].astype(np.uint16),
                    "time": rel,
                },
            )
        )
    out = tmp / f"bag_{beams}"
    pointcloud2.write_cloud_bag(out, clouds, layout="velodyne", storage="sqlite3")
    stamps = np.array([c[0] for c in clouds], dtype=np.int64)
    return out, (stamps, sim.poses_at(stamps, beams=beams, **drive))


def make_pcap(tmp: Path, frames: int, **drive) -> tuple[Path, tuple]:
    """An RS-16 capture of the same drive (600 rpm: 16 x 1800 cells a frame), its exact poses."""
    out, tum = tmp / "rs16.pcap", tmp / "rs16_tum.txt"
    sim.simulate(out, frames=frames + 2, tum_path=tum, **drive)  # + the partial first and last
    return out, evaluation.read_tum(tum)


def run_lidarnn(path: Path, threads: int) -> dict:
    """pipeline.run as ``lidarnn odometry --threads N`` calls it: with 2 a reader thread reads and
    organizes the next frames while this one is matched on two threads; 1 does one after the
    other on one."""
    r = pipeline.run(path, config={"threads": threads})
    table = r.stage_table()
    return {
        "stamps": r.stamps_ns,
        "poses": r.poses,
        "wall_s": r.wall_s,
        "frames": len(r.results),
        "flagged": sum(r.flag_counts().values()),
        "stages_ms": {k: v["median"] for k, v in table.items()},
    }


def lidarnn_rows(name: str, path: Path, truth, reps: int) -> list[dict]:
    """One row per thread count from alternating runs (1, 2, 1, 2, ...): the median frame rate,
    the stage medians of the run at that median; the 2-thread row's ratio against 1 thread."""
    runs = {1: [], 2: []}
    for _ in range(reps):
        for threads in runs:
            runs[threads].append(run_lidarnn(path, threads))
    rows = []
    for threads, rs in runs.items():
        fps = [r["frames"] / r["wall_s"] for r in rs]
        mid = rs[int(np.argsort(fps)[len(fps) // 2])]
        if not all(np.array_equal(r["poses"], rs[0]["poses"]) for r in runs[1] + runs[2]):
            raise RuntimeError(f"{name}: the poses differ between runs")
        rows.append(
            {
                "workload": name,
                "peer": "lidarnn",
                "threads": threads,
                "read_ahead": 2 if threads > 1 else 0,
                "frames": mid["frames"],
                "fps": statistics.median(fps),
                "fps_runs": fps,
                "flagged": mid["flagged"],
                "stages_ms_median": mid["stages_ms"],
                **_accuracy(mid["stamps"], mid["poses"], truth),
            }
        )
    rows[1]["fps_ratio_vs_1_thread"] = rows[1]["fps"] / rows[0]["fps"]
    return rows, runs[1][0]["stamps"]


def run_kiss(path: Path, topic: str | None, threads: int) -> dict:
    from kiss_icp.config import load_config
    from kiss_icp.kiss_icp import KissICP

    if topic is None:
        from kiss_icp.datasets.generic import GenericDataset

        data = GenericDataset(path)
    else:
        from kiss_icp.datasets.rosbag import RosbagDataset

        data = RosbagDataset(path, topic)
    cfg = load_config(None)
    cfg.registration.max_num_threads = threads  # 0: every core (its default)
    kiss = KissICP(cfg)
    poses = []
    t = time.perf_counter()
    for idx in range(len(data)):
        frame, timestamps = data[idx]
        kiss.register_frame(frame, timestamps)
        poses.append(np.array(kiss.last_pose))
    return {"poses": np.array(poses), "wall_s": time.perf_counter() - t, "frames": len(data)}


def _accuracy(stamps, poses, truth) -> dict:
    acc = evaluation.evaluate(stamps, poses, *truth)
    return {
        "ape_m": acc["ape_m"]["rmse"],
        "rpe_m": acc["rpe_m"]["rmse"],
        "rpe_deg": acc["rpe_deg"]["rmse"],
        "path_m": acc["path_m"],
    }


def workload(
    name: str, path: Path, truth, topic: str | None, reps: int, kiss: bool = True
) -> list[dict]:
    """lidarnn on 1 and 2 threads, KISS-ICP on one thread and on every core (``kiss``: it reads
    the files); frame rate = frames / wall time of the whole run (reading included), ratios
    against KISS-ICP's."""
    rows, stamps = lidarnn_rows(name, path, truth, reps)
    for threads, label in ((1, 1), (0, os.cpu_count())) if kiss else ():
        try:
            kiss = run_kiss(path, topic, threads)
        except ImportError as e:
            print(f"skip kiss-icp: {e}", file=sys.stderr)
            break
        # KISS-ICP's poses are in its first frame; lidarnn's stamps pair them with the truth
        rows.append(
            {
                "workload": name,
                "peer": "kiss-icp",
                "threads": label,
                "frames": kiss["frames"],
                "fps": kiss["frames"] / kiss["wall_s"],
                **_accuracy(stamps[: kiss["frames"]], kiss["poses"], truth),
            }
        )
    kiss_fps = {r["threads"]: r["fps"] for r in rows if r["peer"] == "kiss-icp"}
    for r in rows:
        if r["peer"] == "lidarnn" and r["threads"] in kiss_fps:
            r["fps_ratio_vs_kiss_icp_same_threads"] = r["fps"] / kiss_fps[r["threads"]]
        if r["peer"] == "lidarnn" and 1 in kiss_fps:
            r["fps_ratio_vs_kiss_icp_1_thread"] = r["fps"] / kiss_fps[1]
        print(
            f"{name:12s} {r['peer']:8s} {r['threads']} thr {r['fps']:6.1f} frames/s "
            f"(x{r.get('fps_ratio_vs_1_thread', 1.0):.2f})  APE "
            f"{r['ape_m'] * 100:6.2f} cm  RPE {r['rpe_m'] * 100:5.2f} cm "
            f"{r['rpe_deg']:.3f} deg",
            file=sys.stderr,
        )
    return rows


def garage() -> dict:
    folder = _data_dir() / "velodyne-hdl32-garage-pcd"
    if not folder.is_dir():
        return {"skipped": f"{folder} absent"}
    r = pipeline.run(folder)
    return {
        "frames": len(r.results),
        "flagged": sum(r.flag_counts().values()),
        "max_offset_m": float(np.linalg.norm(r.poses[:, :3, 3], axis=1).max()),
        "fps": len(r.results) / r.wall_s,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", help="JSON file to write")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--beams", default=",".join(BEAMS))
    ap.add_argument("--speed-mps", type=float, default=8.0)
    ap.add_argument("--yaw-rate-dps", type=float, default=15.0)
    ap.add_argument("--reps", type=int, default=5, help="alternating runs of each thread count")
    ap.add_argument("--no-pcap", action="store_true", help="no RS-16 capture row")
    a = ap.parse_args()
    drive = {"speed_mps": a.speed_mps, "yaw_rate_dps": a.yaw_rate_dps, "seed": 5, "scene": "street"}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for beams in a.beams.split(","):
            path, truth = make_kitti(Path(tmp), beams, a.frames, **drive)
            rows += workload(f"kitti-{beams}", path, truth, None, a.reps)
            path, truth = make_bag(Path(tmp), beams, a.frames, **drive)
            rows += workload(f"bag-{beams}", path, truth, "/points", a.reps)
        if not a.no_pcap:
            path, truth = make_pcap(Path(tmp), a.frames, **drive)
            rows += workload("pcap-rs16", path, truth, None, a.reps, kiss=False)
    g = garage()
    print(f"garage (static, real): {g}", file=sys.stderr)
    out = {
        "machine": bench.machine(),
        "command": "bench/sequences.py " + " ".join(sys.argv[1:]),
        "drive": drive,
        "rows": rows,
        "garage_pcd": g,
    }
    bench.write_json(out, a.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
