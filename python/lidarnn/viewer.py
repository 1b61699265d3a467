"""A live view of lidarnn's frames and odometry in the Rerun viewer (PyPI ``rerun-sdk``), or an
``.rrd`` recording of it that the viewer opens later (``rerun out.rrd``).

``View.frame`` logs a decoded frame (its points in the sensor frame, coloured by intensity);
``View.odometry`` one registered frame: its points in the world frame, coloured by which base
frame answered each point's nearest-neighbour query, or by the distance computations each query
cost (the paper's two concerns), the base frames in their colours, the trajectory so far and the
frame's per-stage times as scalars. Entity paths: ``sensor/points``, ``world/scan``,
``world/bases/<frame index>``, ``world/trajectory``, ``world/sensor`` (the pose), ``stages/<name>``,
``nn/computations_mean``. Timelines: ``frame`` (the frame index) and ``stamp`` (the frame's
start, a timestamp).
"""

from __future__ import annotations

import os
from typing import Optional, Sequence

import numpy as np

from ._core import Error

#: Base colours (RGB), in the order the bases are given: a scan point takes its base's colour.
BASE_COLOURS = np.array(
    [[230, 25, 75], [60, 180, 75], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60]],
    dtype=np.uint8,
)  # fmt: skip
NO_MATCH = np.array([128, 128, 128], dtype=np.uint8)  # a query that found no base point


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise Error("the viewer needs the package rerun-sdk: pip install rerun-sdk") from None
    return rr


def ramp(values: np.ndarray, hi: Optional[float] = None) -> np.ndarray:
    """Colours (N, 3) uint8 of values from 0 (dark blue) to ``hi`` (default their 99th
    percentile; yellow), a perceptual ramp close to viridis's ends."""
    v = np.asarray(values, dtype=np.float64)
    top = hi if hi is not None else (np.percentile(v, 99) if v.size else 1.0)
    t = np.clip(v / top if top > 0 else np.zeros_like(v), 0.0, 1.0)[:, None]
    lo_c, mid_c, hi_c = (
        np.array([68, 1, 84.0]),
        np.array([33, 145, 140.0]),
        np.array([253, 231, 37.0]),
    )
    c = np.where(t < 0.5, lo_c + (mid_c - lo_c) * (2 * t), mid_c + (hi_c - mid_c) * (2 * t - 1))
    return c.astype(np.uint8)


def _layout():
    """The views: the world (the scan, its bases, the trajectory) large, the sensor's own frame
    (decoded frames), and the stage times and the mean computations a query beside them."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(
                rrb.Spatial3DView(  # behind and above the sensor, following it
                    origin="/world",
                    name="world",
                    eye_controls=rrb.EyeControls3D(
                        position=(-30.0, -20.0, 25.0),
                        look_target=(0.0, 0.0, 0.0),
                        eye_up=(0.0, 0.0, 1.0),
                        tracking_entity="/world/sensor",
                    ),
                ),
                rrb.Spatial3DView(origin="/sensor", name="sensor"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/stages", name="stage times (ms)"),
                rrb.TimeSeriesView(origin="/nn", name="distance computations a query"),
            ),
            column_shares=[3, 1],
        ),
        collapse_panels=True,
    )


def _world(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


class View:
    """One Rerun recording: shown live in a spawned viewer (``spawn=True``), saved to ``path``
    (an ``.rrd`` file), or both. Not for several threads at once (one run logs to it)."""

    def __init__(self, name: str, path: Optional[str | os.PathLike] = None, spawn: bool = False):
        if path is None and not spawn:
            raise Error("a view needs a file to save to or a viewer to spawn")
        rr = _rerun()
        self._rr = rr
        self.rec = rr.RecordingStream("lidarnn")
        if spawn:
            self.rec.spawn()
        if path is not None:
            self.rec.save(os.fspath(path))  # the spawned viewer stays fed: save adds a sink
        self.rec.send_recording_name(name)
        self.rec.send_blueprint(_layout())
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log("sensor", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._trajectory: list[np.ndarray] = []
        self._bases_shown: set = set()

    def _at(self, frame) -> None:
        self.rec.set_time("frame", sequence=int(frame.index))
        self.rec.set_time("stamp", timestamp=np.datetime64(int(frame.start_ns), "ns"))

    def frame(self, frame) -> None:
        """A decoded frame: its valid points in the sensor frame, coloured by intensity."""
        rr = self._rr
        self._at(frame)
        pts = frame.points()
        colours = ramp(frame.intensity[frame.valid], 255.0)
        self.rec.log("sensor/points", rr.Points3D(pts, colors=colours, radii=0.02))

    def odometry(
        self,
        frame,
        T_world_sensor: np.ndarray,
        stages_ms: dict,
        queries: Optional[np.ndarray] = None,
        query_base: Optional[np.ndarray] = None,
        query_computations: Optional[np.ndarray] = None,
        bases: Sequence[tuple[int, np.ndarray, np.ndarray]] = (),
        colour_by: str = "base",
    ) -> None:
        """A registered frame. ``queries`` (N, 3) in the sensor frame with, per query, the index
        into ``bases`` of the base whose point answered it (-1: none) and its distance
        computations; ``bases``: (a key, e.g. the frame index; T_world_base; points in the base's
        frame) of the bases searched, a base no longer given leaving the view. ``colour_by`` "base" or "computations" picks what the scan's colours
        show."""
        rr = self._rr
        self._at(frame)
        T = np.asarray(T_world_sensor, dtype=np.float64)
        self._trajectory.append(T[:3, 3].copy())
        self.rec.log("world/trajectory", rr.LineStrips3D([np.array(self._trajectory)]))
        self.rec.log(
            "world/sensor",
            rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
        )
        shown = set()
        for i, (key, Tb, pts) in enumerate(bases):
            colour = BASE_COLOURS[i % len(BASE_COLOURS)]
            self.rec.log(
                f"world/bases/{key}",
                rr.Points3D(_world(pts, np.asarray(Tb)), colors=colour, radii=0.03),
            )
            shown.add(key)
        for key in self._bases_shown - shown:  # no longer a base: off the view
            self.rec.log(f"world/bases/{key}", rr.Clear(recursive=False))
        self._bases_shown = shown
        if queries is not None and len(queries):
            scan = self._scan(queries, T, query_base, query_computations, colour_by)
            self.rec.log("world/scan", scan)
        for name, ms in stages_ms.items():
            self.rec.log(f"stages/{name}", rr.Scalars(float(ms)))
        if query_computations is not None and len(query_computations):
            self.rec.log("nn/computations_mean", rr.Scalars(float(np.mean(query_computations))))

    def _scan(self, queries, T, query_base, query_computations, colour_by):
        rr = self._rr
        n = len(queries)
        if colour_by == "computations" and query_computations is not None:
            colours = ramp(query_computations)
        elif colour_by == "base" and query_base is not None:
            b = np.asarray(query_base)
            colours = np.where(
                (b >= 0)[:, None], BASE_COLOURS[np.maximum(b, 0) % len(BASE_COLOURS)], NO_MATCH
            ).astype(np.uint8)
        elif colour_by not in ("base", "computations"):
            raise Error(f"colour_by must be 'base' or 'computations', not {colour_by!r}")
        else:
            colours = np.tile(NO_MATCH, (n, 1))
        return rr.Points3D(
            _world(np.asarray(queries, dtype=np.float64), T), colors=colours, radii=0.12
        )

    def close(self) -> None:
        self.rec.flush()
        if hasattr(self.rec, "disconnect"):
            self.rec.disconnect()

    def __enter__(self) -> "View":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
