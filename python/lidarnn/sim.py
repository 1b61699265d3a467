"""The built-in data: a simulated RoboSense RS-16 driving through a ray-cast scene.

It writes real MSOP + DIFOP packets into a pcap (readable by any RS-16 driver) and the exact
sensor poses in TUM format; ``simulate_truth`` also returns every point's true position.
"""

from __future__ import annotations

import os
from typing import Optional

from . import _core


def simulate(path: str | os.PathLike, frames: int = 10, rpm: float = 600, dual: bool = False,
             scene: str = "street", speed_mps: float = 5.0, yaw_rate_dps: float = 0.0,
             seed: int = 1, noise_m: float = 0.0, tum_path: Optional[str | os.PathLike] = None,
             **options) -> dict:
    """Write a simulated capture to ``path``; returns {"packets", "frames"}.

    More options (see cpp/lidarnn/sim/rs16_sim.hpp): distance_resolution_m, vertical_deg, rx_m,
    start_ns, difop_period_s, difop_first, max_range_m, min_range_m, start_azimuth_deg,
    wobble_deg, pose_every_packet.
    """
    opts = dict(frames=frames, rpm=rpm, dual=dual, scene=scene, speed_mps=speed_mps,
                yaw_rate_dps=yaw_rate_dps, seed=seed, noise_m=noise_m, **options)
    r = _core.simulate_rs16(opts, os.fspath(path), os.fspath(tum_path) if tum_path else "", False)
    return {"packets": int(r["packets"]), "frames": frames}


def simulate_truth(path: str | os.PathLike | None = None, **options) -> dict:
    """Simulate (and write ``path`` if given); return the ground truth as numpy arrays:
    per point stamp_ns, azimuth_cdeg, channel, ret, range_m, raw, intensity, xyz (sensor frame
    at the point's time), packet; per frame start pose_stamp_ns and T_world_sensor (4 x 4)."""
    return dict(_core.simulate_rs16(options, os.fspath(path) if path else "", "", True))
