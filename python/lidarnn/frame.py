"""Organized frames: a rings x columns grid in laser order from the split azimuth.

The contract is written down in docs/frame_contract.md. A ``Frame`` is a plain container of numpy
arrays; decoders (``lidarnn.open``) and ``lidarnn.organize`` both produce it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import _core


@dataclass(eq=False)
class Frame:
    """One revolution (or one organized cloud) as a ``rings x columns`` grid.

    Attributes:
        xyz: float32 (rings, columns, 3), metres, sensor frame; NaN where ``valid`` is False.
        valid: bool (rings, columns).
        intensity: uint8 (rings, columns).
        stamp_ns: int64 (rings, columns), per-point time; 0 where no firing reached the cell.
        sensor: sensor model ("rs16", ...) or "organized" for projected clouds.
        index: frame number in its stream.
        second: the other return of a dual-return capture (a ``Frame``), else None.
        raw_distance: uint16 (rings, columns) raw sensor units (decoded frames; zeros otherwise;
            Ouster: the range in mm, 65535 where longer: see range_mm).
        azimuth_cdeg: uint16 (rings, columns) encoder azimuth of each slot, 0.01 deg; 0xFFFF
            where no firing reached the cell.
        range_mm: uint32 (rings, columns) the range as the sensor reports it, mm (Ouster), else
            None.
        signal, near_ir: uint16 (rings, columns) signal and near-infrared photon counts (Ouster
            profiles that have them; near_ir on the first return only), else None. An Ouster
            frame's ``intensity`` is the reflectivity.
        channel_of_ring: uint8 (rings,) laser channel stored in each row.
        vertical_deg: float64 (rings,) elevation of each row's laser.
        calibration: vertical_deg / horizontal_deg per channel, distance_resolution_m, rx_m,
            rz_m and source ("difop", "file:...", "default") of a decoded frame.
        stamp_source: "sensor" (the packet's clock, or a cloud's per-point time field),
            "capture" (capture/receive time), "azimuth" (a cloud without times: from its
            azimuth over one period) or "none".
        split_deg, column_step_deg: where the frame starts and the azimuth width of one column.
        meta: extra per-frame counters (firings, collisions, duplicates, gap_firings, ...).
            A decoded or sequence frame's meta also holds stamp_ns, end_stamp_ns and complete,
            the same values as start_ns, end_ns and complete, for one release.
        start_ns: the frame's time, ns: its first firing, the stamp its pose refers to.
        end_ns: the time of its last firing, ns (a sequence's cloud: start_ns + one period).
        complete: False for a sweep that does not cover a revolution (a capture's partial
            first and last); an organized cloud is a whole sweep.

    ``start_ns``, ``end_ns`` and ``complete`` left None are filled at construction: from
    ``meta``'s stamp_ns, end_stamp_ns and complete where it has them, else the earliest and the
    latest point time (not before start_ns) and True. Changing ``stamp_ns`` or ``meta`` afterwards
    leaves them as they are.
    """

    xyz: np.ndarray
    valid: np.ndarray
    intensity: np.ndarray
    stamp_ns: np.ndarray
    sensor: str = "organized"
    index: int = 0
    second: Optional["Frame"] = None
    raw_distance: Optional[np.ndarray] = None
    azimuth_cdeg: Optional[np.ndarray] = None
    range_mm: Optional[np.ndarray] = None
    signal: Optional[np.ndarray] = None
    near_ir: Optional[np.ndarray] = None
    channel_of_ring: Optional[np.ndarray] = None
    vertical_deg: Optional[np.ndarray] = None
    horizontal_deg: Optional[np.ndarray] = None
    calibration: Optional[dict] = None
    stamp_source: str = "none"
    split_deg: float = 0.0
    column_step_deg: float = 0.0
    meta: dict = field(default_factory=dict)
    start_ns: Optional[int] = None
    end_ns: Optional[int] = None
    complete: Optional[bool] = None

    def __post_init__(self) -> None:
        self._check_shapes()
        if self.channel_of_ring is None:
            self.channel_of_ring = np.arange(self.valid.shape[0], dtype=np.uint8)
        self._fill_times()

    def _fill_times(self) -> None:
        """start_ns, end_ns and complete where the producer left them None."""
        meta = self.meta or {}
        if self.start_ns is None:
            self.start_ns = int(meta["stamp_ns"]) if "stamp_ns" in meta else self.stamp
        if self.end_ns is None:
            last = max(self.start_ns, int(np.max(self.stamp_ns, initial=0)))
            self.end_ns = int(meta["end_stamp_ns"]) if "end_stamp_ns" in meta else last
        if self.complete is None:
            self.complete = bool(meta.get("complete", True))

    def _check_shapes(self) -> None:
        """lidarnn.Error (a ValueError) unless the arrays form one rings x columns grid."""
        valid = np.asarray(self.valid)
        if valid.ndim != 2:
            raise _core.Error(
                f"valid must be (rings, columns), got shape {valid.shape}: an organized "
                "frame is a grid; lidarnn.organize() makes one from an (N, 3) cloud"
            )
        r, c = valid.shape
        for name, want in (("xyz", (r, c, 3)), ("intensity", (r, c)), ("stamp_ns", (r, c))):
            got = np.shape(getattr(self, name))
            if got != want:
                raise _core.Error(
                    f"{name} has shape {got}, expected {want} (rings, columns"
                    f"{', 3' if name == 'xyz' else ''})"
                )

    def grid_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xyz float32, valid uint8, stamp_ns int64), C-contiguous, as the core takes them;
        the shapes are checked again (arrays may have been replaced since construction)."""
        self._check_shapes()
        return (
            np.ascontiguousarray(self.xyz, dtype=np.float32),
            np.ascontiguousarray(self.valid, dtype=np.uint8),
            np.ascontiguousarray(self.stamp_ns, dtype=np.int64),
        )

    @property
    def rings(self) -> int:
        return self.valid.shape[0]

    @property
    def columns(self) -> int:
        return self.valid.shape[1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape

    @property
    def ring(self) -> np.ndarray:
        """uint16 (rings, columns): the ring of every cell (its row)."""
        return np.broadcast_to(np.arange(self.rings, dtype=np.uint16)[:, None], self.shape)

    @property
    def column(self) -> np.ndarray:
        """uint16 (rings, columns): the column (azimuth index) of every cell."""
        return np.broadcast_to(np.arange(self.columns, dtype=np.uint16)[None, :], self.shape)

    @property
    def stamp(self) -> int:
        """Frame time: the earliest point time, ns (0 if the frame has no time stamps)."""
        s = self.stamp_ns[self.stamp_ns != 0]
        return int(s.min()) if s.size else 0

    @property
    def num_valid(self) -> int:
        return int(np.count_nonzero(self.valid))

    def points(self) -> np.ndarray:
        """(N, 3) float32 valid points in storage order (row-major: ring, then column)."""
        return self.xyz[self.valid]

    def __repr__(self) -> str:
        dual = ", dual" if self.second is not None else ""
        return (
            f"Frame(sensor={self.sensor!r}, index={self.index}, shape={self.shape}, "
            f"valid={self.num_valid}{dual})"
        )
