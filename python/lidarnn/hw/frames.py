"""Frames as the hardware sees them: the raw grid and pose the converter takes, and the NNT in
the array's units."""

from __future__ import annotations

import numpy as np

from .. import _core
from ..evaluation import read_tum
from .design import FULL


def check_supported(frame) -> None:
    """ValueError unless the twin can take the frame: its converter's formats
    (lidarnn/fixed/formats.hpp) and the array's storage positions (addr_bits)."""
    if frame.sensor == "ouster":
        raise ValueError(
            "hw: Ouster frames are not supported by the hardware twin: its converter takes "
            "16-bit raw distances on a 0.01 deg azimuth grid (RoboSense, Velodyne), and Ouster's "
            "ranges reach 19 bits of mm over columns of 360/1024 deg (0.35156 deg, off that grid "
            "by up to 0.005 deg: 9 mm at 100 m); the software engines and odometry take them"
        )
    cells = frame.rings * frame.columns
    if cells > 1 << FULL["addr_bits"]:
        raise ValueError(
            f"hw: a {frame.rings} x {frame.columns} frame has {cells:,} cells; the array "
            f"addresses {1 << FULL['addr_bits']:,} per base (addr_bits {FULL['addr_bits']}, its "
            "largest)"
        )


def hw_frame(frame, pose=None) -> "_core.HwFrame":
    """A decoded Frame (with its raw grid and calibration) and its pose (4 x 4, default I)."""
    if frame.raw_distance is None or frame.azimuth_cdeg is None or frame.calibration is None:
        raise ValueError("hw: the frame has no raw grid (decode it from a capture)")
    check_supported(frame)
    T = np.eye(4) if pose is None else np.ascontiguousarray(pose, dtype=np.float64)
    return _core.HwFrame(
        np.ascontiguousarray(frame.raw_distance, dtype=np.uint16),
        np.ascontiguousarray(frame.azimuth_cdeg, dtype=np.uint16),
        np.ascontiguousarray(frame.valid, dtype=np.uint8),
        np.ascontiguousarray(frame.channel_of_ring, dtype=np.uint8),
        dict(frame.calibration),
        T,
    )


def read_frames(path, count: int, sensor: str = "auto", **options) -> list:
    """The first `count` complete frames of a capture."""
    from .. import io

    out = []
    for f in io.open(path, sensor=sensor, **options):
        if f.complete:
            out.append(f)
        if len(out) == count:
            break
    if len(out) < count:
        raise ValueError(f"hw: {path} holds {len(out)} complete frames, {count} needed")
    return out


def nnt_mm2(nnt_m: float) -> int:
    """The NNT as the array compares it: (round(nnt in mm))^2."""
    mm = int(round(nnt_m * 1000))
    return mm * mm


def poses_at_frames(tum_path, frames) -> list:
    """Each frame's pose (4 x 4) from a TUM file: the one whose stamp is nearest the frame's
    start (``Frame.start_ns``)."""
    stamps_ns, poses = read_tum(tum_path)
    if len(stamps_ns) == 0:
        raise ValueError(f"hw: {tum_path} holds no poses")
    out = []
    for f in frames:
        out.append(poses[np.argmin(np.abs(stamps_ns - f.start_ns))])
    return out
