"""The built-in data: simulated LiDARs driving through a ray-cast scene.

``simulate`` writes a RoboSense RS-16's real MSOP + DIFOP packets into a pcap (readable by any
RS-16 driver) and the exact sensor poses in TUM format; ``simulate_truth`` also returns every
point's true position. ``simulate_sequence`` writes unorganized point-cloud sequences of a generic
spinning LiDAR (VLP-16, HDL-32E, HDL-64E or OS-128-like beam tables, or any list) as a KITTI
odometry folder or as PCD files, with exact poses; ``simulate_clouds`` returns them in memory.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from . import _checks, _core
from .formats import write_kitti_bin, write_pcd


def simulate(
    path: str | os.PathLike,
    frames: int = 10,
    rpm: float = 600,
    dual: bool = False,
    scene: str = "street",
    speed_mps: float = 5.0,
    yaw_rate_dps: float = 0.0,
    seed: int = 1,
    noise_m: float = 0.0,
    tum_path: Optional[str | os.PathLike] = None,
    **options,
) -> dict:
    """Write a simulated capture to ``path``; returns {"packets", "frames"}.

    More options (see cpp/lidarnn/sim/rs16_sim.hpp): distance_resolution_m, vertical_deg, rx_m,
    start_ns, difop_period_s, difop_first, max_range_m, min_range_m, start_azimuth_deg,
    wobble_deg, pose_every_packet.
    """
    opts = dict(
        frames=frames,
        rpm=rpm,
        dual=dual,
        scene=scene,
        speed_mps=speed_mps,
        yaw_rate_dps=yaw_rate_dps,
        seed=seed,
        noise_m=noise_m,
        **options,
    )
    r = _core.simulate_rs16(opts, os.fspath(path), os.fspath(tum_path) if tum_path else "", False)
    return {"packets": int(r["packets"]), "frames": frames}


def simulate_truth(path: str | os.PathLike | None = None, **options) -> dict:
    """Simulate (and write ``path`` if given); return the ground truth as numpy arrays:
    per point stamp_ns, azimuth_cdeg, channel, ret, range_m, raw, intensity, xyz (sensor frame
    at the point's time), packet; per frame start pose_stamp_ns and T_world_sensor (4 x 4)."""
    return dict(_core.simulate_rs16(options, os.fspath(path) if path else "", "", True))


# ---- spinning LiDAR sequences ---------------------------------------------------------------

PRESETS = ("vlp16", "hdl32", "hdl64", "os128")
FORMATS = ("kitti", "pcd")
# KITTI files hold each laser's sweep after the other's; the ROS velodyne driver publishes column
# by column.
_DEFAULT_ORDER = {"kitti": "laser", "pcd": "firing"}


def uniform_beams(n: int, low_deg: float = -15.0, high_deg: float = 15.0) -> list[float]:
    """n elevations evenly over [low_deg, high_deg] (the VLP-16's span by default), laser 0 the
    lowest; one beam points at 0 deg."""
    n = _checks.integer("beams", n, 1, 1024)
    return [0.0] if n == 1 else np.linspace(low_deg, high_deg, n).tolist()


def simulate_clouds(**options) -> dict:
    """Simulate a spinning LiDAR in memory (options as cpp/lidarnn/sim/spinning_sim.hpp:
    beams (a preset name or an elevation list in laser order), vertical_deg, firing_offset_ns,
    columns, rpm, first_frame, frames, speed_mps, yaw_rate_dps, wobble_deg, scene, seed, noise_m,
    min_range_m, max_range_m, start_ns, order, threads).

    Returns {"beams", "columns", "rpm", "order", "vertical_deg", "firing_offset_ns",
    "ring_of_laser", "frames"}; each frame a dict of xyz (N, 3) float32 in the sensor frame at
    each point's own stamp_ns (the cloud is skewed by the motion, as a real one), intensity uint8,
    ring uint16 (elevation rank, 0 = lowest, as velodyne_pointcloud's), laser uint16 (index into
    vertical_deg), column uint32, stamp_ns int64, and start_ns / end_ns (its first / last firing)
    with T_world_sensor_start / T_world_sensor_end (4 x 4) there."""
    return dict(_core.simulate_spinning(options))


def poses_at(stamps_ns, **options) -> np.ndarray:
    """T_world_sensor (N, 4, 4) of the drive ``simulate_clouds(**options)`` simulates, at any
    stamps: each point's pose at its firing time is ``poses_at(frame["stamp_ns"], **options)``."""
    stamps = np.ascontiguousarray(stamps_ns, dtype=np.int64).reshape(-1)
    return _core.spinning_poses(options, stamps)


def simulate_sequence(
    out_dir: str | os.PathLike,
    format: str = "kitti",  # noqa: A002
    beams: str | Sequence[float] = "hdl64",
    frames: int = 10,
    ring_field: bool = True,
    time_field: bool = True,
    order: Optional[str] = None,
    tum_path: Optional[str | os.PathLike] = None,
    **options,
) -> dict:
    """Write a simulated spinning-LiDAR sequence into the folder ``out_dir``.

    format "kitti": the KITTI odometry layout, velodyne/000000.bin ... (float32 x y z
    reflectance 0..1, points in laser order: laser id after laser id, each sweep starting at the
    back of the sensor), times.txt (seconds from the first scan's first firing), poses.txt (3 x 4
    row-major T_world_sensor at each scan's first firing, the world = the first scan's sensor
    frame). format "pcd": <stamp_ns>.pcd per scan (binary; stamp_ns = its first firing), points
    in firing order, fields x y z intensity (float32 0..255) ring (uint16, elevation rank, 0 =
    lowest) time (float32 seconds after the stamp), as velodyne_pointcloud writes them; ring and
    time left out when ring_field / time_field are False. Both: poses_tum.txt (TUM, absolute
    stamps, the simulator's world: z up, the ground at z = 0), also written to tum_path if given.

    order: "laser", "firing" or "elevation" (laser order, highest beam first), default by format.
    Other options as simulate_clouds (columns, rpm, speed_mps, yaw_rate_dps, wobble_deg, scene,
    seed, noise_m, min_range_m, max_range_m, start_ns, first_frame, threads). Scans are simulated
    one at a time, so memory does not grow with frames.

    Returns {"frames", "points", "beams", "lasers", "columns", "format", "order", "dir",
    "files", "stamps_ns", "tum", "poses", "times"} (poses / times None for pcd)."""
    if format not in FORMATS:
        raise _core.Error(f"format must be one of {', '.join(FORMATS)}, got {format!r}")
    for name, flag in (("ring_field", ring_field), ("time_field", time_field)):
        if not isinstance(flag, bool):
            raise _core.Error(f"{name} must be True or False, got {flag!r}")
    frames = _checks.integer("frames", frames, 1)
    first = _checks.integer("first_frame", options.pop("first_frame", 0), 0)
    opts = dict(options, beams=beams, order=order or _DEFAULT_ORDER[format])
    out = Path(out_dir)
    scan_dir = out / "velodyne" if format == "kitti" else out
    scan_dir.mkdir(parents=True, exist_ok=True)

    files, stamps, poses, points, head = [], [], [], 0, None
    for k in range(frames):
        r = simulate_clouds(**opts, first_frame=first + k, frames=1)
        head = head or r
        f = r["frames"][0]
        if format == "kitti":
            path = scan_dir / f"{k:06d}.bin"
            write_kitti_bin(path, f["xyz"], f["intensity"].astype(np.float32) / np.float32(255))
        else:
            path = scan_dir / f"{f['start_ns']}.pcd"
            write_pcd(path, f["xyz"], _pcd_fields(f, ring_field, time_field))
        files.append(str(path))
        stamps.append(f["start_ns"])
        poses.append(f["T_world_sensor_start"])
        points += len(f["stamp_ns"])
    stamps_ns, poses_w = np.array(stamps, dtype=np.int64), np.array(poses)
    written = _write_poses(out, format, stamps_ns, poses_w, tum_path)
    return {
        "frames": frames,
        "points": points,
        "beams": head["beams"],
        "lasers": len(head["vertical_deg"]),
        "columns": head["columns"],
        "format": format,
        "order": head["order"],
        "dir": str(out),
        "files": files,
        "stamps_ns": stamps_ns,
        **written,
    }


def _pcd_fields(f: dict, ring_field: bool, time_field: bool) -> dict:
    """velodyne_pointcloud's PointXYZIRT after x y z: intensity, ring, time."""
    fields = {"intensity": f["intensity"].astype(np.float32)}
    if ring_field:
        fields["ring"] = f["ring"]
    if time_field:
        fields["time"] = ((f["stamp_ns"] - f["start_ns"]) * 1e-9).astype(np.float32)
    return fields


def _write_poses(
    out: Path,
    format: str,
    stamps_ns: np.ndarray,
    poses_w: np.ndarray,  # noqa: A002
    tum_path: Optional[str | os.PathLike],
) -> dict:
    """poses_tum.txt (and tum_path); for KITTI also poses.txt (relative to the first scan) and
    times.txt."""
    from .trajectory import write_trajectory

    tum = out / "poses_tum.txt"
    write_trajectory(tum, stamps_ns, poses_w, "tum")
    if tum_path:
        write_trajectory(tum_path, stamps_ns, poses_w, "tum")
    if format != "kitti":
        return {"tum": str(tum), "poses": None, "times": None}
    R0, t0 = poses_w[0, :3, :3], poses_w[0, :3, 3]
    rel = np.repeat(np.eye(4)[None], len(poses_w), axis=0)
    rel[:, :3, :3] = R0.T @ poses_w[:, :3, :3]
    rel[:, :3, 3] = (poses_w[:, :3, 3] - t0) @ R0
    write_trajectory(out / "poses.txt", stamps_ns, rel, "kitti")
    with open(out / "times.txt", "w") as f:
        f.writelines(f"{(s - stamps_ns[0]) * 1e-9:.9e}\n" for s in stamps_ns)
    return {"tum": str(tum), "poses": str(out / "poses.txt"), "times": str(out / "times.txt")}
