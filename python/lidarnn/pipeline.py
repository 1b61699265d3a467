"""The odometry pipeline as the CLI runs it: decode -> convert -> cache -> transform -> search ->
ICP -> base decision for every frame of a source, with per-stage timing (its plot:
``lidarnn.plot``; trajectory files: ``lidarnn.trajectory``; the accuracy against ground truth:
``lidarnn.evaluation``)."""

from __future__ import annotations

import os
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from . import _core
from .io import Stream
from .frame import Frame
from .io import open as open_source
from .odometry import STAGES, FrameResult, Odometry, poses_of, stamps_of
from .plot import plot  # noqa: F401 - lidarnn.pipeline.plot, kept for one release


@dataclass
class Run:
    results: list[FrameResult] = field(default_factory=list)
    frames_read: int = 0
    skipped_incomplete: int = 0
    latency_ms: list[float] = field(default_factory=list)  # frame handed out -> pose out
    period_ms: float = 0.0  # sensor period (median frame interval)
    stats: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    wall_s: float = 0.0
    config: dict = field(default_factory=dict)  # the odometry's options, defaults included
    guessed: int = 0  # frames given a guess from the prior
    unguessed: int = 0  # frames after the first outside the prior's span (predicted as usual)

    @property
    def poses(self) -> np.ndarray:
        return poses_of(self.results)

    @property
    def stamps_ns(self) -> np.ndarray:
        return stamps_of(self.results)

    def stage_table(self) -> dict[str, dict[str, float]]:
        """stage -> {median, p99, mean} milliseconds per frame (frames after the first)."""
        rows = self.results[1:] or self.results
        out = {}
        for s in STAGES + ("total",):
            v = np.array(
                [
                    sum(r.ms.get(k, 0.0) for k in STAGES) if s == "total" else r.ms.get(s, 0.0)
                    for r in rows
                ]
            )
            if v.size:
                out[s] = {
                    "median": float(np.median(v)),
                    "p99": float(np.percentile(v, 99)),
                    "mean": float(v.mean()),
                }
        return out

    @property
    def reprojected(self) -> int:
        """Frames re-projected onto the first frame's grid (their own grid differed)."""
        return sum(r.reprojected for r in self.results)

    def flag_counts(self) -> dict[str, int]:
        """Flagged frames by reason."""
        return dict(Counter(r.flag for r in self.results if not r.ok))

    def deadline_misses(self) -> int:
        """Frames whose processing (decode to pose) took longer than the sensor period."""
        if not self.period_ms:
            return 0
        return int(
            sum(sum(r.ms.get(k, 0.0) for k in STAGES) > self.period_ms for r in self.results)
        )


class Prior:
    """A motion prior from another source (wheel odometry, an IMU, GNSS): sensor poses
    ``T_world_sensor`` (N, 4, 4) at increasing stamps, in any world frame. ``motion(t0, t1)`` is
    the sensor's motion between two stamps, each pose interpolated on the constant twist between
    its neighbours (the odometry's own model); None outside the prior's span."""

    def __init__(self, stamps_ns: np.ndarray, poses: np.ndarray):
        self.stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        self.poses = np.asarray(poses, dtype=np.float64)
        if (
            self.poses.ndim != 3
            or self.poses.shape[1:] != (4, 4)
            or len(self.poses) != len(self.stamps_ns)
        ):
            raise ValueError(
                f"a prior needs N stamps and (N, 4, 4) poses, got {self.stamps_ns.shape} "
                f"and {self.poses.shape}"
            )
        if len(self.stamps_ns) < 2 or np.any(np.diff(self.stamps_ns) <= 0):
            raise ValueError("a prior needs at least two poses at strictly increasing stamps")
        # the core's icp::rigid_violation over all poses at once, so that an unusable prior
        # fails here, not in the middle of a run
        R = np.where(np.isfinite(self.poses), self.poses, 0.0)[:, :3, :3]  # NaN: no det warning
        rigid = (
            np.isfinite(self.poses).all(axis=(1, 2))
            & np.all(self.poses[:, 3] == [0, 0, 0, 1], axis=1)
            & (np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2)) <= 1e-6)
            & (np.linalg.det(R) > 0)
        )
        if not rigid.all():
            raise ValueError(f"prior pose {int(np.argmin(rigid))} is not a finite rigid transform")

    def at(self, stamp_ns: int) -> Optional[np.ndarray]:
        st = self.stamps_ns
        if stamp_ns < st[0] or stamp_ns > st[-1]:
            return None
        i = int(np.clip(np.searchsorted(st, stamp_ns, side="right") - 1, 0, len(st) - 2))
        a, b = self.poses[i], self.poses[i + 1]
        s = (stamp_ns - st[i]) / (st[i + 1] - st[i])
        return a @ _core.se3_interpolate(np.ascontiguousarray(np.linalg.inv(a) @ b), float(s))

    def motion(self, t0_ns: int, t1_ns: int) -> Optional[np.ndarray]:
        a, b = self.at(t0_ns), self.at(t1_ns)
        return None if a is None or b is None else np.linalg.inv(a) @ b


#: Frames the reader thread decodes ahead of the matching when the odometry has threads > 1:
#: two keep it busy while a slow frame (a new base's build) is matched.
_READ_AHEAD = 2


class _ReadAhead:
    """Frames of a stream read by a thread of their own, at most ``depth`` ahead, so that reading
    and organizing the next frame overlap matching this one (both release the GIL in C++). Each
    item is (frame or None at the end, seconds spent producing it); an exception in the reader
    is raised in the consumer. Bounded in bytes by ``depth`` frames (a grid holds at most
    lidarnn.organize.MAX_CELLS cells). ``close`` stops the reader (Ctrl-C, max_frames)."""

    def __init__(self, it, depth: int):
        self._it, self._q = it, queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="lidarnn-read-ahead", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            while not self._stop.is_set():
                t0 = time.perf_counter()
                frame = next(self._it, None)
                item = (frame, time.perf_counter() - t0)
                while not self._stop.is_set():
                    try:
                        self._q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if frame is None:
                    return
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            self._q.put((e, 0.0))

    def next(self):
        while True:
            try:
                item, seconds = self._q.get(timeout=0.1)  # a timeout keeps Ctrl-C responsive
            except queue.Empty:
                continue
            if isinstance(item, BaseException):
                raise item
            return item, seconds

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


def run(
    source: str | os.PathLike | Stream,
    config: Optional[dict] = None,
    sensor: str = "auto",
    reader_options: Optional[dict] = None,
    complete_only: bool = True,
    max_frames: Optional[int] = None,
    on_frame: Optional[Callable[[FrameResult], None]] = None,
    prior: Optional[Prior] = None,
    read_ahead: Optional[int] = None,
    on_match: Optional[Callable[[Frame, FrameResult], None]] = None,
) -> Run:
    """Runs the odometry over a source (a path or URI, or an open ``Stream``: a live one opened
    before its sender starts). Incomplete frames (the partial first and last revolutions, by
    default) are skipped and counted. ``prior``: each frame after the first is guessed at the
    last pose moved by the prior's motion between the two frames' stamps (``Odometry.register``'s
    ``T_guess``); frames outside its span are predicted as without one, and counted.
    The odometry's ``threads`` option sets how many threads the run uses: with 1, one thread
    reads and matches each frame in turn; above 1, a reader thread decodes and organizes the
    next frames while the current one is matched on ``threads`` threads (the poses are the
    same). ``read_ahead``: frames the reader thread may decode ahead (0: no reader thread;
    None: 2 when ``threads`` is above 1, else 0). A frame's ``ms["decode"]`` is what reading
    and organizing it cost, whichever thread did it. ``on_match(frame, result)``: called with
    each registered frame, its result holding the final match's queries and answers
    (``Odometry.keep_query_details``: what the viewer and the MCAP output show); it may drop
    them (set them None) to keep the run's memory flat."""
    stream = (
        open_source(source, sensor=sensor, **(reader_options or {}))
        if isinstance(source, (str, os.PathLike))
        else source
    )
    # the library's rule and the run's agree: partial sweeps are registered only when asked for
    config = {"include_incomplete": not complete_only, **(config or {})}

    def new_odometry(**options) -> Odometry:
        odom = Odometry(**options)
        if on_match:
            odom.keep_query_details()
        return odom

    odom = new_odometry(**config)  # the options checked before anything is read
    out = Run(config={k: v for k, v in odom.config.items() if k != "T_world_first"})
    threads = odom.config["threads"]
    if read_ahead is None:
        read_ahead = _READ_AHEAD if threads > 1 else 0
    it = iter(stream)
    ahead = _ReadAhead(it, read_ahead) if read_ahead > 0 else None

    def next_frame():
        if ahead is not None:
            return ahead.next()
        t0 = time.perf_counter()
        frame = next(it, None)
        return frame, time.perf_counter() - t0

    t_start = time.perf_counter()
    try:
        while max_frames is None or len(out.results) < max_frames:
            frame, read_s = next_frame()
            t_ready = time.perf_counter()
            if frame is None:
                break
            out.frames_read += 1
            if complete_only and not frame.complete:
                out.skipped_incomplete += 1
                continue
            if (
                not out.results
                and frame.meta.get("ring_source") == "uniform"
                and "metric" not in config
            ):
                # rows of its own choosing leave cells without grid neighbours, so no normal:
                # a ring-less cloud is matched point to point (measured: docs/sequences.md)
                odom = new_odometry(**{**config, "metric": "point_to_point"})
                out.config["metric"] = "point_to_point"
            res = odom.register_frame(frame, _guess(prior, out, frame))
            t_done = time.perf_counter()
            res.ms["decode"] = max(0.0, read_s * 1e3 - res.ms.get("convert", 0.0))
            out.latency_ms.append((t_done - t_ready) * 1e3)
            out.results.append(res)
            if on_match:
                on_match(frame, res)
            if on_frame:
                on_frame(res)
    finally:
        if ahead is not None:
            ahead.close()
    out.wall_s = time.perf_counter() - t_start
    st = out.stamps_ns
    if st.size > 1:
        out.period_ms = float(np.median(np.diff(st))) * 1e-6
    out.stats = stream.stats()
    out.cache = odom.cache_stats()
    return out


def _guess(prior: Optional[Prior], out: Run, frame) -> Optional[np.ndarray]:
    """The frame's pose from the prior's motion since the last frame, counted in ``out``."""
    if prior is None or not out.results:
        return None
    last = out.results[-1]
    delta = prior.motion(last.stamp_ns, frame.start_ns)
    if delta is None:
        out.unguessed += 1
        return None
    out.guessed += 1
    return last.T_world_sensor @ delta
