"""LiDAR odometry: the paper's loop (cache -> pose transform -> NN search -> ICP -> base frames)
over organized frames, with KISS-ICP-like ease of use.

>>> odom = lidarnn.Odometry(engine="exact")
>>> for frame in lidarnn.open("drive.pcap"):
...     T_world_sensor = odom.register(frame)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import _core
from ._compat import warn_renamed
from .frame import Frame

#: Options ``Odometry`` accepts, with their defaults: the C++ option list
#: (``visit_options`` in cpp/lidarnn/odometry/odometry.hpp, as ``_core.options("odometry")``).
DEFAULTS = {name: default for name, _, default, _ in _core.options("odometry")}

STAGES = (
    "decode",
    "convert",
    "cache",
    "deskew",
    "subsample",
    "transform",
    "search",
    "solve",
    "build",
)


@dataclass
class FrameResult:
    """What ``Odometry.register_frame`` learnt about one frame."""

    frame_index: int
    stamp_ns: int
    T_world_sensor: np.ndarray
    ok: bool  # False: flagged (see flag); the pose is the prediction
    flag: str
    base: bool  # kept as a base frame
    iterations: int
    converged: bool
    queries: int
    correspondences: int
    rmse_m: float
    computations: int
    ms: dict = field(default_factory=dict)  # stage -> milliseconds for this frame
    nn_dist_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reprojected: bool = False  # its grid differed from the first frame's: projected onto that
    # with Odometry.keep_query_details (the viewer): the final match's queries (N, 3), sensor
    # frame, deskewed; the index into base_frames of the base that answered each (-1: none);
    # each one's distance computations; the frame index of each base
    query_xyz_m: Optional[np.ndarray] = None
    query_base: Optional[np.ndarray] = None
    query_computations: Optional[np.ndarray] = None
    query_dist_m: Optional[np.ndarray] = None  # each answer's distance (NaN: none)
    base_frames: Optional[np.ndarray] = None
    deskewed_xyz_m: Optional[np.ndarray] = None  # (rings * columns, 3): the grid as matched


def reproject(frame: Frame, like: Frame) -> Frame:
    """``frame``'s valid points (with their intensity and stamps) projected onto ``like``'s grid:
    its rows' vertical angles, columns and split."""
    from .organize import organize

    angles = np.unique(np.asarray(like.vertical_deg, dtype=np.float64))
    if angles.size != like.rings:
        raise _core.Error(
            f"frame {frame.index}: its {frame.shape} grid differs from the first "
            f"frame's {like.shape}, whose rows have no distinct vertical angles to "
            f"project onto"
        )
    v = frame.valid
    out = organize(
        frame.xyz[v],
        vertical_angles_deg=angles,
        columns=like.columns,
        split_deg=like.split_deg,
        intensity=frame.intensity[v],
        stamp_ns=frame.stamp_ns[v].astype(np.int64),
    )
    out.index, out.sensor, out.stamp_source = frame.index, frame.sensor, frame.stamp_source
    out.start_ns, out.end_ns, out.complete = frame.start_ns, frame.end_ns, frame.complete
    out.meta = {
        **(frame.meta or {}),
        "reprojected_from": list(frame.shape),
        "reprojection_dropped": out.meta["collisions"] + out.meta["dropped"],
    }
    return out


def frame_stamp_ns(frame: Frame) -> int:
    """``frame.start_ns``, kept for one release."""
    warn_renamed("frame_stamp_ns(frame)", "frame.start_ns", "lidarnn.odometry")
    return frame.start_ns


def poses_of(results: list[FrameResult]) -> np.ndarray:
    """(N, 4, 4) ``T_world_sensor`` of each result."""
    return np.array([r.T_world_sensor for r in results]).reshape(-1, 4, 4)


def stamps_of(results: list[FrameResult]) -> np.ndarray:
    """(N,) ``stamp_ns`` of each result."""
    return np.array([r.stamp_ns for r in results], dtype=np.int64)


class Odometry:
    """Frame-to-bases odometry. ``register(frame)`` returns the frame's 4 x 4 ``T_world_sensor``
    (the first frame defines the world unless ``T_world_first`` is given).

    A frame that does not cover a revolution (``frame.complete`` False: a capture's
    partial first and last sweeps) is skipped unless ``include_incomplete=True``: its result is
    flagged "incomplete revolution", its pose the predicted one, and it never becomes the world
    or a base (as ``lidarnn odometry`` does without ``--include-incomplete``).

    A frame whose grid differs from the first frame's (another organize() estimate, a
    sensor mode change) is re-projected onto that grid (``FrameResult.reprojected``), not
    flagged.

    Thread safety: one ``register`` at a time (frame order is the trajectory); a second thread
    calling it while one runs gets ``lidarnn.Error``. ``cache_stats`` may be read meanwhile."""

    def __init__(self, **config):
        unknown = set(config) - set(DEFAULTS) - {"T_world_first"}
        if unknown:
            raise TypeError(
                f"unknown odometry option(s): {', '.join(sorted(unknown))}; "
                f"known: {', '.join(DEFAULTS)}, T_world_first"
            )
        self.config = {**DEFAULTS, **config}
        core_cfg = dict(self.config)
        if core_cfg.get("T_world_first") is not None:
            T = np.ascontiguousarray(core_cfg["T_world_first"], np.float64)
            if T.shape != (4, 4):
                raise _core.Error(f"T_world_first must be a 4 x 4 matrix, got shape {T.shape}")
            core_cfg["T_world_first"] = T
        self._core = _core.Odometry(core_cfg)
        self.results: list[FrameResult] = []
        self._grid: Frame | None = None  # the first registered frame: its grid is the bases'

    def register_frame(self, frame: Frame, T_guess=None) -> FrameResult:
        """Registers one frame; returns everything learnt about it (pose, flags, stage times).

        ``T_guess`` (optional, 4 x 4): the frame's pose ``T_world_sensor`` at its stamp from
        another source (wheel odometry, an IMU, a GNSS fix), in this odometry's world. It
        replaces the constant-velocity prediction (on the first frame, ``T_world_first``); the
        match starts there, and until a prediction error is known the fine stage alone is
        tried from it first, so a good guess saves the second frame its coarse stages. Not a
        finite rigid transform: ``lidarnn.Error``, and the frame is not registered."""
        guess = None
        if T_guess is not None:
            guess = np.ascontiguousarray(T_guess, dtype=np.float64)
            if guess.shape != (4, 4):
                raise _core.Error(
                    f"T_guess must be a 4 x 4 matrix T_world_sensor, got shape {guess.shape}"
                )
        xyz, valid, stamps = frame.grid_arrays()  # shapes checked before anything else
        reprojected = False
        if self._grid is None and frame.num_valid:
            self._grid = frame
        elif self._grid is not None and frame.shape != self._grid.shape:
            frame, reprojected = reproject(frame, self._grid), True
            xyz, valid, stamps = frame.grid_arrays()
        meta = frame.meta or {}
        r = self._core.register(
            xyz,
            valid,
            stamps,
            int(frame.start_ns),
            int(frame.end_ns),
            int(frame.index),
            bool(frame.complete),
            guess,
        )
        res = FrameResult(**r, reprojected=reprojected)
        if "convert_ns" in meta:
            res.ms["convert"] = meta["convert_ns"] * 1e-6
        self.results.append(res)
        return res

    def keep_query_details(self, on: bool = True) -> None:
        """Each result then also holds its final match's queries and which base answered each
        (``FrameResult.query_*``, ``base_frames``): what the viewer shows. Memory grows with the
        results kept; off by default."""
        self._core.keep_query_details(bool(on))

    def register(self, frame: Frame, T_guess=None) -> np.ndarray:
        """Registers one frame (``T_guess``: see ``register_frame``); returns its 4 x 4
        ``T_world_sensor``."""
        return self.register_frame(frame, T_guess).T_world_sensor

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) poses of every frame registered so far."""
        return poses_of(self.results)

    @property
    def stamps_ns(self) -> np.ndarray:
        return stamps_of(self.results)

    def cache_stats(self) -> dict:
        """The frame cache: budget, slot size, slots allocated and occupied, bases, counters."""
        return dict(self._core.cache_stats())
