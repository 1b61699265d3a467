"""Unorganized clouds (KITTI .bin, PCD, PLY, numpy) -> organized frames, by projection.

The projection runs in C++ (``cpp/lidarnn/frame/organize.hpp``): ring = nearest vertical angle of
the point's elevation (or, for a scan stored laser after laser such as KITTI's, its laser),
column from the clockwise azimuth atan2(-y, x), one point per cell (the one nearest the column
centre). Angles and columns are estimated when not given.
"""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from . import _core
from ._checks import integer, real
from .formats import read_grid_comment, read_points
from .frame import Frame

#: Most rings x columns a grid may have (cpp/lidarnn/frame/organize.hpp, kMaxOrganizeCells).
MAX_CELLS = _core.organize_max_cells

# Per-point intensity fields as the common writers name them (CloudCompare adds "scalar_",
# ouster-ros also writes "reflectivity"); the first present is used.
INTENSITY_FIELDS = ("intensity", "scalar_intensity", "reflectance", "reflectivity", "i")


def organize(
    points,
    vertical_angles_deg=None,
    columns: Optional[int] = None,
    rings: Optional[int] = None,
    split_deg: float = 0.0,
    intensity=None,
    stamp_ns=None,
) -> Frame:
    """Projects a cloud onto a rings x columns :class:`Frame` (sensor "organized").

    Args:
        points: (N, 3) or (N, >=4) array (column 3 is the intensity unless ``intensity`` is
            given), or a path read by :func:`lidarnn.formats.read_points` (.bin .pcd .ply .npy
            .npz; its intensity field and a ``stamp_ns`` field are used).
        vertical_angles_deg: the lasers' elevations; None estimates them from the data.
        columns: grid columns; None estimates them (azimuth step of consecutive points of a ring,
            or the fewest columns with under 1 % collisions when the input has no firing order).
        rings: how many angles to estimate; None counts the clear peaks.
        split_deg: azimuth of column 0's left edge.
        intensity: (N,) per point; floats all within [0, 1] (KITTI reflectance) are scaled by
            255, other values are rounded and clipped to 0..255.
        stamp_ns: (N,) int64 per-point time (Frame.stamp_source "sensor"), else stamps are 0.

    ``meta`` holds ``collisions`` (points that lost their cell) and ``dropped`` (NaN, zero range
    or outside the ring range). A grid of more than ``MAX_CELLS`` (2^23) rings x columns is a
    :class:`lidarnn.Error`, raised before it is allocated.
    """
    if isinstance(points, (str, os.PathLike)):
        xyz, fields = read_points(points)
        if intensity is None:
            intensity = next((fields[k] for k in INTENSITY_FIELDS if k in fields), None)
        if stamp_ns is None:
            stamp_ns = fields.get("stamp_ns")
        if (
            vertical_angles_deg is None
            and columns is None
            and rings is None
            and {"ring", "column"} <= set(fields)
        ):
            return _organize_placed(
                xyz, fields, read_grid_comment(points), split_deg, intensity, stamp_ns
            )
    else:
        arr = np.asarray(points)
        if arr.ndim != 2 or arr.shape[1] < 3 or arr.dtype.kind not in "fiu":
            raise ValueError(
                f"points must be a numeric (N, 3) or (N, >=4) array, got {arr.dtype} {arr.shape}"
            )
        xyz = arr[:, :3]
        if intensity is None and arr.shape[1] >= 4:
            intensity = arr[:, 3]
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    n = len(xyz)

    if vertical_angles_deg is not None:
        angles = np.asarray(vertical_angles_deg, dtype=np.float64)
        if angles.ndim != 1 or angles.size == 0:
            raise ValueError(
                f"vertical_angles_deg must be a non-empty list of angles, got shape {angles.shape}"
            )
        if rings is not None and rings != angles.size:
            raise ValueError(f"rings={rings} but {angles.size} vertical angles were given")
        angles = angles.tolist()
    else:
        angles = None
        if rings is None:  # a scan stored laser after laser (KITTI): its lasers are its rows
            laser_order = _laser_order_frame(xyz, columns, split_deg, intensity, stamp_ns)
            if laser_order is not None:
                return laser_order
    res = _core.organize(
        xyz,
        angles,
        0 if rings is None else integer("rings", rings),
        0 if columns is None else integer("columns", columns),
        real("split_deg", split_deg),
    )
    return _frame(res, n, intensity, stamp_ns, split_deg)


def _laser_order_frame(
    xyz: np.ndarray, columns: Optional[int], split_deg: float, intensity, stamp_ns
) -> Optional[Frame]:
    """The Frame of a cloud in laser order, one row per laser (lidarnn.sequence's rule), or
    None when the points are not in laser order. An HDL-64E's lasers sit at different heights,
    so its elevations alone blur into fewer peaks (23 of 64 on a KITTI scan)."""
    from .sequence import Cloud, _grid_from_order

    grid = _grid_from_order([Cloud(xyz, {})], real("split_deg", split_deg))
    if grid is None:
        return None
    res = _core.organize(
        xyz,
        grid.vertical_deg.tolist(),
        0,
        0 if columns is None else integer("columns", columns),
        grid.split_deg,
        laser_order=True,
        laser_start_deg=grid.start_deg,
    )
    return _frame(res, len(xyz), intensity, stamp_ns, split_deg)


def _frame(res: dict, n: int, intensity, stamp_ns, split_deg: float) -> Frame:
    """The Frame of a _core.organize result, with the points' intensity and stamps moved to
    their cells."""
    src = res["source_index"]
    filled = src >= 0
    grid_intensity = np.zeros(src.shape, dtype=np.uint8)
    grid_stamp = np.zeros(src.shape, dtype=np.int64)
    if intensity is not None:
        grid_intensity[filled] = _intensity_u8(intensity, n)[src[filled]]
    if stamp_ns is not None:
        stamp_ns = np.asarray(stamp_ns)
        if stamp_ns.shape != (n,) or stamp_ns.dtype.kind not in "iu":
            raise ValueError(
                f"stamp_ns must be integer ({n},), got {stamp_ns.dtype} {stamp_ns.shape}"
            )
        grid_stamp[filled] = stamp_ns[src[filled]]
    cols = res["columns"]
    stamped = grid_stamp[grid_stamp != 0]
    return Frame(
        xyz=res["xyz"],
        valid=res["valid"].view(bool),
        intensity=grid_intensity,
        stamp_ns=grid_stamp,
        sensor="organized",
        vertical_deg=res["vertical_deg"],
        stamp_source="sensor" if stamp_ns is not None else "none",
        split_deg=float(split_deg),
        column_step_deg=360.0 / cols if cols else 0.0,
        meta={"collisions": res["collisions"], "dropped": res["dropped"]},
        start_ns=int(stamped.min()) if stamped.size else 0,
        end_ns=int(stamped.max()) if stamped.size else 0,
        complete=True,
    )


def _organize_placed(
    xyz: np.ndarray, fields: dict, grid: Optional[dict], split_deg: float, intensity, stamp_ns
) -> Frame:
    """A cloud that says where each point goes (``ring`` and ``column`` fields, as write_frame
    writes them) on exactly that grid: its header's rings x columns, else the largest ring and
    column + 1; each row's angle is its points' median elevation."""
    from .sequence import indices_within, row_angles

    ring = np.asarray(fields["ring"]).astype(np.int64)
    column = np.asarray(fields["column"]).astype(np.int64)
    rings = grid["rings"] if grid else int(ring.max(initial=-1)) + 1
    cols = max(grid["columns"] if grid else int(column.max(initial=-1)) + 1, 1)
    if grid and not split_deg:
        split_deg = grid["split_deg"]
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    angles = row_angles(xyz, ring, rings)
    res = _core.organize(
        xyz,
        angles.tolist(),
        0,
        cols,
        real("split_deg", split_deg),
        indices_within(ring, rings),
        indices_within(column, cols),
    )
    return _frame(res, len(xyz), intensity, stamp_ns, split_deg)


def _intensity_u8(values, n: int) -> np.ndarray:
    values = np.asarray(values)
    if values.shape != (n,) or values.dtype.kind not in "fiub":
        raise ValueError(f"intensity must be numeric ({n},), got {values.dtype} {values.shape}")
    if values.dtype.kind != "f":
        return np.clip(values, 0, 255).astype(np.uint8)
    finite = np.isfinite(values)
    v = np.where(finite, values, 0.0)
    if v.size and v.min() >= 0.0 and v.max() <= 1.0:
        v = v * 255.0
    return np.clip(np.rint(v), 0, 255).astype(np.uint8)
