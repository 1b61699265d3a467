#!/usr/bin/env python3
"""Odometry on point-cloud sequences against exact poses, KISS-ICP in the same run.

Simulated 16/32/64/128-beam drives written as KITTI folders (laser order, no ring field) and as
PointCloud2 bags (velodyne_pointcloud layout, firing order, ring and time), and the real garage
HDL-32 PCD folder (static). Each side reads the files itself; frame rate = frames / wall time of
the whole run:
  * lidarnn as its users call it: ``pipeline.run(path)`` (what ``lidarnn odometry PATH`` runs):
    reading, organizing onto the sequence grid, deskew, matching; one thread (read_ahead 0) and
    with the reader thread of the CLI (read_ahead 2: two threads); the per-stage split is in
    the row (decode = reading + organizing);
  * KISS-ICP's own pipeline parts: its dataloader (``GenericDataset`` for folders,
    ``RosbagDataset`` for bags) and ``KissICP`` with its default config (``load_config(None)``)
    on one thread and on every core (its default).
Accuracy: evo-style APE (rmse after SE(3) alignment) and RPE per frame (lidarnn.evaluation).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/sequences.py -o bench/results/sequences.json
"""

from __future__ import annotations

import argparse
import os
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


def run_lidarnn(path: Path, read_ahead: int) -> dict:
    """pipeline.run as ``lidarnn odometry`` calls it: read_ahead 2 lets a reader thread read
    and organize the next frame while this one is matched; 0 does one after the other."""
    r = pipeline.run(path, read_ahead=read_ahead)
    table = r.stage_table()
    return {
        "stamps": r.stamps_ns,
        "poses": r.poses,
        "wall_s": r.wall_s,
        "frames": len(r.results),
        "flagged": sum(r.flag_counts().values()),
        "stages_ms": {k: v["median"] for k, v in table.items()},
    }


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


def workload(name: str, path: Path, truth, topic: str | None) -> list[dict]:
    """lidarnn with and without read-ahead, KISS-ICP on one thread and on every core; frame rate
    = frames / wall time of the whole run (reading included), ratios against KISS-ICP's."""
    rows = []
    for read_ahead, threads in ((0, 1), (2, 2)):
        ours = run_lidarnn(path, read_ahead)
        rows.append(
            {
                "workload": name,
                "peer": "lidarnn",
                "threads": threads,
                "read_ahead": read_ahead,
                "frames": ours["frames"],
                "fps": ours["frames"] / ours["wall_s"],
                "flagged": ours["flagged"],
                "stages_ms_median": ours["stages_ms"],
                **_accuracy(ours["stamps"], ours["poses"], truth),
            }
        )
    for threads, label in ((1, 1), (0, os.cpu_count())):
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
                **_accuracy(ours["stamps"][: kiss["frames"]], kiss["poses"], truth),
            }
        )
    kiss_fps = {r["threads"]: r["fps"] for r in rows if r["peer"] == "kiss-icp"}
    for r in rows:
        if r["peer"] == "lidarnn" and r["threads"] in kiss_fps:
            r["fps_ratio_vs_kiss_icp_same_threads"] = r["fps"] / kiss_fps[r["threads"]]
        if r["peer"] == "lidarnn" and 1 in kiss_fps:
            r["fps_ratio_vs_kiss_icp_1_thread"] = r["fps"] / kiss_fps[1]
        print(
            f"{name:12s} {r['peer']:8s} {r['threads']} thr {r['fps']:6.1f} frames/s  APE "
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
    a = ap.parse_args()
    drive = {"speed_mps": a.speed_mps, "yaw_rate_dps": a.yaw_rate_dps, "seed": 5, "scene": "street"}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for beams in a.beams.split(","):
            path, truth = make_kitti(Path(tmp), beams, a.frames, **drive)
            rows += workload(f"kitti-{beams}", path, truth, None)
            path, truth = make_bag(Path(tmp), beams, a.frames, **drive)
            rows += workload(f"bag-{beams}", path, truth, "/points")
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
