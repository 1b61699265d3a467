#!/usr/bin/env python3
"""Odometry accuracy and speed against ground truth, peers in the same run.

Simulated RS-16 drives (exact poses) at several speeds and yaw rates, the HDL-32 scan pair
against its two published estimates, and real frames (Velodyne, RoboSense, Ouster) moved by known
motions and along a known path. For each: lidarnn's odometry (exact and kdtree engines),
KISS-ICP (PyPI kiss-icp) and small_gicp (PyPI small-gicp, scan-to-model VGICP, as its odometry
example). Frames are decoded once; only registration is timed, per frame, one thread each;
each drive runs --reps times per peer and a frame counts with its least time (medians over
frames of those).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/odometry.py -o bench/results/odometry.json
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import lidarnn
from lidarnn import bench, evaluation
from lidarnn.odometry import DEFAULTS, Odometry

SCENARIOS = [  # scene, speed m/s, yaw deg/s
    ("street", 5.0, 0.0),
    ("street", 10.0, 20.0),
    ("street", 20.0, 60.0),
    ("room", 3.0, 45.0),
]


def _frames(scene, speed, yaw, n, tmp):
    from lidarnn.sim import simulate

    pcap, tum = Path(tmp) / f"{scene}_{speed}_{yaw}.pcap", Path(tmp) / f"{scene}_{speed}_{yaw}.tum"
    simulate(pcap, frames=n, scene=scene, speed_mps=speed, yaw_rate_dps=yaw, seed=3, tum_path=tum)
    frames = [f for f in lidarnn.open(pcap) if f.meta.get("complete")]
    return frames, evaluation.read_tum(tum)


def run_lidarnn(frames, engine, **config):
    odo = Odometry(engine=engine, **{"threads": 1, **config})  # one thread, as KISS-ICP runs
    ms = []
    for f in frames:
        t = time.perf_counter()
        odo.register(f)
        ms.append((time.perf_counter() - t) * 1e3)
    flagged = sum(not r.ok for r in odo.results)
    # the 5 ms goal is for search + matching: the engine (its rebuilds included), the
    # pose transform, the search and the solve, without decode, cache, deskew and subsampling
    sm = [
        sum(r.ms.get(k, 0.0) for k in ("build", "transform", "search", "solve"))
        for r in odo.results
    ]
    stages = {}
    for r in odo.results:
        for k, v in r.ms.items():
            stages[k] = stages.get(k, 0.0) + v
    return odo.poses, ms, flagged, {"search_match_ms": sm, "stages_ms": stages}


# A motion prior from another source over one frame (0.1 s), as wheel odometry or an IMU give
# it: 5 cm along x and 0.3 deg of yaw off the truth
GUESS_ERROR = (0.05, 0.3)


def second_frame_with_a_guess(frames, gt, reps):
    """The second frame's search + matching (ms, least of reps, alternated) without and with a
    pose guess GUESS_ERROR off the truth, and how far apart the two poses came out (mm)."""
    gst, gT = gt
    at = [gT[np.argmin(np.abs(gst - f.meta["stamp_ns"]))] for f in frames[:2]]
    a = np.radians(GUESS_ERROR[1])
    D = np.eye(4)
    D[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    D[0, 3] = GUESS_ERROR[0]
    guess = np.linalg.inv(at[0]) @ at[1] @ D  # in the odometry's world: the first frame's pose
    ms, poses, its = {False: [], True: []}, {}, {}
    for _ in range(max(1, reps)):
        for guided in (False, True):
            odo = Odometry(threads=1)
            odo.register(frames[0])
            poses[guided] = odo.register(frames[1], guess if guided else None)
            r = odo.results[1]
            ms[guided].append(
                sum(r.ms.get(k, 0.0) for k in ("build", "transform", "search", "solve"))
            )
            its[guided] = r.iterations
    return {
        "second_frame_ms": float(min(ms[False])),
        "second_frame_guided_ms": float(min(ms[True])),
        "second_frame_iterations": its[False],
        "second_frame_guided_iterations": its[True],
        "guess_error_m_deg": list(GUESS_ERROR),
        "guided_pose_difference_mm": float(
            np.linalg.norm(poses[True][:3, 3] - poses[False][:3, 3]) * 1e3
        ),
    }


def _points_and_times(f):
    v = f.valid
    pts = f.xyz[v].astype(np.float64)
    st = f.stamp_ns[v].astype(np.float64)
    period = 1e8
    return pts, np.clip((st - f.stamp) / period, 0, 1)


def run_kiss(frames, deskew=True):
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    cfg = KISSConfig()
    cfg.data.max_range = 100.0
    cfg.data.deskew = deskew
    cfg.registration.max_num_threads = 1
    cfg.mapping.voxel_size = 1.0
    kiss = KissICP(cfg)
    poses, ms = [], []
    for f in frames:
        pts, ts = _points_and_times(f)
        t = time.perf_counter()
        kiss.register_frame(pts, ts)
        ms.append((time.perf_counter() - t) * 1e3)
        poses.append(np.array(kiss.last_pose))
    return np.array(poses), ms, 0


def run_small_gicp(frames):
    import small_gicp

    vmap = small_gicp.GaussianVoxelMap(1.0)
    T = np.eye(4)
    prev = [np.eye(4), np.eye(4)]
    poses, ms = [], []
    for i, f in enumerate(frames):
        pts, _ = _points_and_times(f)
        t = time.perf_counter()
        pc, _tree = small_gicp.preprocess_points(pts, downsampling_resolution=0.25, num_threads=1)
        if i > 0:
            pred = prev[1] @ (np.linalg.inv(prev[0]) @ prev[1])  # constant velocity
            r = small_gicp.align(vmap, pc, pred, max_correspondence_distance=1.0, num_threads=1)
            T = r.T_target_source
        vmap.insert(pc, T)
        ms.append((time.perf_counter() - t) * 1e3)
        prev = [prev[1], T]
        poses.append(T.copy())
    return np.array(poses), ms, 0


PEERS = {
    "lidarnn-exact": lambda fr: run_lidarnn(fr, "exact"),
    "lidarnn-kdtree": lambda fr: run_lidarnn(fr, "kdtree"),
    "kiss-icp": run_kiss,
    "small_gicp": run_small_gicp,
}


REAL = [
    "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap",
    "velodyne-hdl32e-veloview/monterey-first-100-packets.pcap",
    "velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap",
    "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap",
    # Ouster (the metadata JSON beside each): one complete frame each, the sensor standing still
    "ouster-sdk-pcaps/OS-2-128-U1_v2.3.0_1024x10.pcap",
    "ouster-sdk-pcaps/OS-1-32-G_v2.1.1_1024x10.pcap",
    "ouster-sdk-pcaps/OS-0-32-U1_v2.2.0_1024x10.pcap",
]
MOTIONS = [(0.5, 1.0), (1.0, 5.0), (2.0, 10.0)]  # metres along a diagonal, degrees of yaw


def _label(rel: str) -> str:
    """A capture's name in the rows: its folder, or for the Ouster folder of several sensors the
    sensor's (OS-2-128-U1)."""
    folder = rel.split("/")[0]
    return Path(rel).stem.split("_")[0] if folder == "ouster-sdk-pcaps" else folder


def _data_dir() -> Path:
    return Path(
        os.environ.get("LIDARNN_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
    )


def real_known_motions() -> list[dict]:
    """A real frame and the same frame seen from a pose moved by a known motion, with half its
    cells dropped at random and 1 cm of range noise (so the two are not the same samples): the
    error of the recovered motion in mm and mdeg."""
    rows = []
    rng = np.random.default_rng(4)
    for rel in REAL:
        p = _data_dir() / rel
        if not p.exists():
            continue
        frame = next(f for f in lidarnn.open(p) if f.meta.get("complete"))
        for dist, yaw in MOTIONS:
            a = np.radians(yaw)
            T = np.eye(4)
            T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
            T[:3, 3] = [dist * 0.8, dist * 0.6, 0.02 * dist]
            Ti = np.linalg.inv(T)
            xyz = frame.xyz.astype(np.float64)
            r = np.linalg.norm(xyz, axis=-1, keepdims=True)
            xyz = xyz * (1 + rng.normal(0, 0.01, r.shape) / np.where(r > 0, r, 1))
            keep = frame.valid & (rng.random(frame.valid.shape) < 0.5)
            xyz = np.where(keep[..., None], xyz @ Ti[:3, :3].T + Ti[:3, 3], np.nan)
            moved = replace(
                frame,
                xyz=xyz.astype(np.float32),
                valid=keep,
                index=1,
                meta={},
                start_ns=frame.stamp + 100_000_000,
                end_ns=frame.stamp + 100_000_000,
                complete=True,
            )
            # the default thinned bases, and every base point searched (base_voxel_m 0)
            for base_voxel in (DEFAULTS["base_voxel_m"], 0.0):
                odo = Odometry(deskew=False, voxel_m=0.5, base_voxel_m=base_voxel, threads=1)
                odo.register(frame)
                t = time.perf_counter()
                est = odo.register(moved)
                ms = (time.perf_counter() - t) * 1e3
                e = np.linalg.inv(T) @ est
                rows.append(
                    {
                        "capture": _label(rel),
                        "motion_m": dist,
                        "motion_deg": yaw,
                        "base_voxel_m": base_voxel,
                        "error_mm": float(np.linalg.norm(e[:3, 3]) * 1e3),
                        "error_mdeg": float(
                            np.degrees(np.arccos(np.clip((np.trace(e[:3, :3]) - 1) / 2, -1, 1)))
                            * 1e3
                        ),
                        "ms": ms,
                        "ok": bool(odo.results[-1].ok),
                    }
                )
    return rows


# Real frames moved along a path: 1.3 m and 2 deg a frame (a car at 47 km/h turning at
# 20 deg/s), 10 frames, each the capture's next complete frame (they cycle through its first
# PATH_SOURCE_FRAMES, recorded standing still: the HDL-32E capture starts to move after its 8th)
PATH_STEP = (1.3, 2.0)
PATH_FRAMES = 10
PATH_SOURCE_FRAMES = 6


def _path_pose(k: int) -> np.ndarray:
    a = np.radians(PATH_STEP[1] * k)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:3, 3] = [PATH_STEP[0] * k, 0.1 * PATH_STEP[0] * k, 0.0]
    return T


def real_path_frames(path: Path) -> tuple[list, list]:
    """The capture's first complete frames, each seen from the k-th pose of the path (its points
    moved by the inverse pose), with the path's poses. A proxy of a real moving capture: real
    samples, noise and gaps, but no motion within a sweep and no change of occlusion."""
    real = [f for f in lidarnn.open(path) if f.complete][:PATH_SOURCE_FRAMES]
    frames, poses = [], []
    for k in range(PATH_FRAMES):
        f, T = real[k % len(real)], _path_pose(k)
        Ti = np.linalg.inv(T)
        xyz = f.xyz.astype(np.float64) @ Ti[:3, :3].T + Ti[:3, 3]
        dt = k * 100_000_000 - (f.start_ns - real[0].start_ns)
        frames.append(
            replace(
                f,
                xyz=np.where(f.valid[..., None], xyz, np.nan).astype(np.float32),
                index=k,
                meta={},
                stamp_ns=f.stamp_ns + dt,
                start_ns=f.start_ns + dt,
                end_ns=f.end_ns + dt,
            )
        )
        poses.append(T)
    return frames, poses


def _path_errors_mm(poses, truth) -> tuple[float, float]:
    e = [np.linalg.norm((np.linalg.inv(g) @ p)[:3, 3]) * 1e3 for p, g in zip(poses, truth)]
    return float(np.mean(e)), float(np.max(e))


def real_paths(reps: int) -> list[dict]:
    """lidarnn's Odometry and KISS-ICP on each real capture moved along the path, deskew off on
    both sides (the moved frames have no motion within a sweep), every frame from the first
    counted (the start-up frames: the first match with no motion known, the first prediction):
    the sum of each frame's least time over ``reps`` runs."""
    rows = []
    for rel in REAL:
        p = _data_dir() / rel
        if not p.exists():
            continue
        frames, truth = real_path_frames(p)
        runs = {
            "lidarnn-exact": lambda: run_lidarnn(frames, "exact", deskew=False),
            "kiss-icp": lambda: run_kiss(frames, deskew=False),
        }
        # the peers alternated repetition by repetition: a shared machine's slow spells (here
        # up to 1.5x, lasting seconds) then fall on both sides alike
        results: dict[str, list] = {name: [] for name in runs}
        for _ in range(max(1, reps)):
            for name, fn in runs.items():
                if name not in results:
                    continue
                try:
                    results[name].append(fn())
                except ImportError as e:
                    print(f"skip {name}: {e}", file=sys.stderr)
                    del results[name]
        out = {}
        for name, res in results.items():
            ms = np.min([r[1] for r in res], axis=0)
            mean_mm, max_mm = _path_errors_mm(res[-1][0], truth)
            out[name] = {
                "workload": f"real-path-{_label(rel)}",
                "peer": name,
                "frames": len(frames),
                "frame_points": int(frames[0].valid.size),
                "valid_points": int(frames[0].num_valid),
                "step_m_deg": list(PATH_STEP),
                "reps": max(1, reps),
                "ms_total": float(ms.sum()),
                "ms_first_two": float(ms[:2].sum()),
                "ms_per_frame": [float(x) for x in ms],
                "error_mm_mean": mean_mm,
                "error_mm_max": max_mm,
                "flagged": int(res[-1][2]),
            }
            if name == "lidarnn-exact":  # the stages of the quickest run
                quick = min(res, key=lambda r: sum(r[1]))
                out[name]["stages_ms"] = quick[3]["stages_ms"]
        if "kiss-icp" in out and "lidarnn-exact" in out:
            out["lidarnn-exact"]["x_kiss_icp"] = (
                out["kiss-icp"]["ms_total"] / out["lidarnn-exact"]["ms_total"]
            )
        rows += list(out.values())
    return rows


def hdl32_pair() -> list[dict]:
    """The HDL-32 scan pair: lidarnn's registration vs both published estimates."""
    data = _data_dir()
    d = data / "scan-pair-hdl32" / "small_gicp"
    if not d.exists():
        return []
    T_sg = np.loadtxt(d / "T_target_source.txt").reshape(4, 4)
    fg = data / "scan-pair-hdl32" / "fast_gicp" / "relative.txt"
    T_fg = np.loadtxt(fg).reshape(4, 4) if fg.exists() else None
    # the clouds come without ring or time fields: organize() estimates the 32 rings and columns
    tgt = lidarnn.organize(d / "target.ply")
    src = lidarnn.organize(
        d / "source.ply", vertical_angles_deg=tgt.vertical_deg, columns=tgt.columns
    )
    rows = []
    for engine in ("exact", "kdtree"):
        odo = Odometry(engine=engine, deskew=False, voxel_m=0.5, threads=1)
        odo.register(tgt)
        t = time.perf_counter()
        T = odo.register(replace(src, index=1, start_ns=100_000_000, end_ns=100_000_000))
        ms = (time.perf_counter() - t) * 1e3
        row = {"workload": "hdl32-scan-pair", "engine": engine, "ms": ms}
        for name, ref in (("small_gicp", T_sg), ("fast_gicp", T_fg)):
            if ref is None:
                continue
            e = np.linalg.inv(ref) @ T
            row[f"vs_{name}_mm"] = float(np.linalg.norm(e[:3, 3]) * 1e3)
            row[f"vs_{name}_mdeg"] = float(
                np.degrees(np.arccos(np.clip((np.trace(e[:3, :3]) - 1) / 2, -1, 1))) * 1e3
            )
        rows.append(row)
    return rows


# the simulated drives, the HDL-32 scan pair, real frames moved by known motions, real paths
PARTS = ("sim", "pair", "known", "paths")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", help="JSON file to write")
    # 20 frames (2 s): the simulated scenes are finite, and past about 2.4 s the faster paths
    # reach a building (street, 10 m/s and 20 deg/s) or leave the room through a wall, which
    # measures the end of the scene, not the odometry
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--peers", default=",".join(PEERS), help="comma-separated subset")
    # every peer runs each drive this many times afresh (the same poses each time); a frame's
    # time is its least over the runs, so a burst of the shared machine's load in one run does
    # not count; the figures reported are medians over the frames of those least times
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument(
        "--parts", default=",".join(PARTS), help=f"comma-separated subset of {','.join(PARTS)}"
    )
    a = ap.parse_args()
    unknown = sorted(set(a.peers.split(",")) - set(PEERS))
    if unknown:
        ap.error(f"unknown peers {unknown}; known: {', '.join(PEERS)}")
    parts = set(a.parts.split(","))
    if parts - set(PARTS):
        ap.error(f"unknown parts {sorted(parts - set(PARTS))}; known: {', '.join(PARTS)}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scene, speed, yaw in SCENARIOS if "sim" in parts else []:
            frames, gt = _frames(scene, speed, yaw, a.frames, tmp)
            stamps = np.array([f.meta["stamp_ns"] for f in frames], dtype=np.int64)
            for name in a.peers.split(","):
                try:
                    runs = [PEERS[name](frames) for _ in range(max(1, a.reps))]
                except ImportError as e:
                    print(f"skip {name}: {e}", file=sys.stderr)
                    continue
                poses, _, flagged, *extra = runs[-1]
                ms = np.min([r[1] for r in runs], axis=0)
                if extra:
                    sm = np.min([r[3]["search_match_ms"] for r in runs], axis=0)
                    # the goal is per frame: the mean and the worst frame with the median
                    extra = [
                        {
                            "search_match_ms_median": float(np.median(sm[1:])),
                            "search_match_ms_mean": float(np.mean(sm[1:])),
                            "search_match_ms_max": float(np.max(sm[1:])),
                            # the first match (no motion known) and the frames after it
                            "search_match_ms_first": float(sm[1]),
                            "search_match_ms_later_max": float(np.max(sm[2:])),
                        }
                    ]
                acc = evaluation.evaluate(stamps, poses, *gt)
                row = {
                    "workload": f"sim-{scene}-{speed:g}mps-{yaw:g}dps",
                    "peer": name,
                    "frames": len(frames),
                    "frame_points": int(frames[0].valid.size),
                    "reps": max(1, a.reps),
                    "ms_per_frame_median": float(np.median(ms[1:])),
                    "ms_per_frame_p99": float(np.percentile(ms[1:], 99)),
                    "fps": float(1e3 / np.mean(ms[1:])),
                    "flagged": flagged,
                    **acc,
                    **(extra[0] if extra else {}),
                }
                if name == "lidarnn-exact":
                    row.update(second_frame_with_a_guess(frames, gt, a.reps))
                    print(
                        f"{row['workload']:28s} second frame {row['second_frame_ms']:.1f} ms, "
                        f"with a guess {GUESS_ERROR[0] * 100:g} cm / {GUESS_ERROR[1]:g} deg off "
                        f"{row['second_frame_guided_ms']:.1f} ms ({row['guided_pose_difference_mm']:.2f} mm apart)",
                        file=sys.stderr,
                    )
                rows.append(row)
                sm = (
                    f" (search + matching {extra[0]['search_match_ms_median']:.1f}, mean "
                    f"{extra[0]['search_match_ms_mean']:.1f}, max {extra[0]['search_match_ms_max']:.1f})"
                    if extra
                    else ""
                )
                print(
                    f"{row['workload']:28s} {name:15s} {row['ms_per_frame_median']:8.1f} ms{sm} "
                    f"ATE {acc['ate_m']:.3f} m drift {acc['drift_pct']:.2f} %",
                    file=sys.stderr,
                )
    pair = hdl32_pair() if "pair" in parts else []
    for r in pair:
        print(f"hdl32 pair {r['engine']}: {r}", file=sys.stderr)
    real = real_known_motions() if "known" in parts else []
    for r in real:
        print(
            f"real {r['capture']:28s} {r['motion_m']} m {r['motion_deg']} deg, base voxel "
            f"{r['base_voxel_m']} m: "
            f"{r['error_mm']:.2f} mm {r['error_mdeg']:.1f} mdeg",
            file=sys.stderr,
        )
    paths = real_paths(a.reps) if "paths" in parts else []
    for r in paths:
        print(
            f"{r['workload']:36s} {r['peer']:15s} {r['ms_total']:8.1f} ms over {r['frames']} "
            f"frames (first two {r['ms_first_two']:.1f}), error mean {r['error_mm_mean']:.1f} "
            f"max {r['error_mm_max']:.1f} mm"
            + (f", {r['x_kiss_icp']:.2f}x KISS-ICP" if "x_kiss_icp" in r else ""),
            file=sys.stderr,
        )
    out = {
        "machine": bench.machine(),
        "rows": rows,
        "hdl32_pair": pair,
        "real_known_motions": real,
        "real_paths": paths,
    }
    bench.write_json(out, a.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
