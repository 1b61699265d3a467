"""``lidarnn simulate``: a simulated RS-16 capture or point-cloud sequence."""

from __future__ import annotations

import argparse
import sys

from ._common import EXIT_OK, positive
from .options import Renamed


def cmd_simulate(a: argparse.Namespace) -> int:
    from .. import Error
    from ..sim import simulate, simulate_sequence

    sequence_only = {
        "--beams": a.beams,
        "--columns": a.columns,
        "--order": a.order,
        "--no-ring-field": a.no_ring_field or None,
        "--no-time-field": a.no_time_field or None,
    }
    if a.format == "pcap":
        given = [k for k, v in sequence_only.items() if v is not None]
        if given:
            raise Error(
                f"{', '.join(given)}: only for --format kitti or pcd (the pcap is an RS-16)"
            )
        r = simulate(
            a.output,
            frames=a.frames,
            rpm=a.rpm,
            dual=a.dual,
            scene=a.scene,
            speed_mps=a.speed_mps,
            yaw_rate_dps=a.yaw_rate_dps,
            seed=a.seed,
            noise_m=a.noise_m,
            tum_path=a.tum,
        )
        print(
            f"{r['packets']} packets, {r['frames']} frames -> {a.output}"
            + (f"; ground truth -> {a.tum}" if a.tum else ""),
            file=sys.stderr,
        )
        return EXIT_OK
    if a.dual:
        raise Error("--dual: only for --format pcap (the sequences hold the strongest return)")
    if a.format == "kitti" and (a.no_ring_field or a.no_time_field):
        raise Error(
            "--no-ring-field, --no-time-field: only for --format pcd (KITTI .bin holds "
            "x y z reflectance)"
        )
    r = simulate_sequence(
        a.output,
        format=a.format,
        beams=_beams(a.beams or "hdl64"),
        frames=a.frames,
        columns=a.columns,
        rpm=a.rpm,
        scene=a.scene,
        speed_mps=a.speed_mps,
        yaw_rate_dps=a.yaw_rate_dps,
        seed=a.seed,
        noise_m=a.noise_m,
        ring_field=not a.no_ring_field,
        time_field=not a.no_time_field,
        order=a.order,
        tum_path=a.tum,
    )
    print(
        f"{r['frames']} scans, {r['points']} points ({r['beams']}: {r['lasers']} lasers x "
        f"{r['columns']} columns, {r['order']} order) -> {a.output}/; poses -> {r['tum']}"
        + (f", {r['poses']}" if r["poses"] else "")
        + (f", {a.tum}" if a.tum else ""),
        file=sys.stderr,
    )
    return EXIT_OK


def _beams(text: str):
    """--beams: a preset name, or N: N beams evenly over -15..+15 deg (sim.uniform_beams)."""
    from .. import Error
    from ..sim import PRESETS, uniform_beams

    if text in PRESETS:
        return text
    if not text.isdigit():
        raise Error(
            f"--beams must be one of {', '.join(PRESETS)} or a number of beams, got {text!r}"
        )
    return uniform_beams(int(text))


def add_parser(sub) -> None:
    s = sub.add_parser(
        "simulate",
        help="write a simulated RS-16 capture or point-cloud sequence",
        description="Ray-cast a scene along a trajectory: write real RS-16 "
        "MSOP + DIFOP packets into a pcap, or a spinning LiDAR's "
        "unorganized scans with exact poses (KITTI odometry folder, "
        "or PCD files as the ROS velodyne driver writes them).",
    )
    s.add_argument(
        "-o", "--output", required=True, help="pcap file to write; a folder for kitti / pcd"
    )
    s.add_argument(
        "--format",
        choices=["pcap", "kitti", "pcd"],
        default="pcap",
        help="pcap (RS-16 packets, default), kitti (velodyne/*.bin, times.txt, "
        "poses.txt, poses_tum.txt) or pcd (<stamp_ns>.pcd, poses_tum.txt)",
    )
    s.add_argument("--frames", type=int, default=10, help="revolutions (default 10)")
    s.add_argument("--rpm", type=float, default=600, help="300, 600 (default) or 1200")
    s.add_argument("--dual", action="store_true", help="pcap: dual-return mode")
    s.add_argument(
        "--beams",
        help="kitti / pcd: vlp16, hdl32, hdl64 (default), os128, or N: N "
        "beams evenly over -15..+15 deg fired together",
    )
    s.add_argument(
        "--columns",
        type=positive(int),
        help="kitti / pcd: columns per revolution (default by --beams: 1800, 2170, "
        "2000, 2048; N beams 2048)",
    )
    s.add_argument(
        "--order",
        choices=["laser", "firing", "elevation"],
        help="kitti / pcd: point order (default laser for kitti, firing for pcd)",
    )
    s.add_argument("--no-ring-field", action="store_true", help="pcd: no ring field")
    s.add_argument("--no-time-field", action="store_true", help="pcd: no per-point time field")
    s.add_argument("--scene", default="street", choices=["street", "room"])
    s.add_argument("--speed-mps", type=float, default=5.0, help="speed, m/s (default 5)")
    s.add_argument("--yaw-rate-dps", type=float, default=0.0, help="yaw rate, deg/s (default 0)")
    s.add_argument("--noise-m", type=float, default=0.0, help="range noise sigma, m")
    for old, new in (
        ("--speed", "speed_mps"),
        ("--yaw-rate", "yaw_rate_dps"),
        ("--noise", "noise_m"),
    ):
        s.add_argument(old, type=float, dest=new, action=Renamed, help=argparse.SUPPRESS)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--tum", help="also write the ground-truth poses (TUM format) here")
    s.set_defaults(func=cmd_simulate)
