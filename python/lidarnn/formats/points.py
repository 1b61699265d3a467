"""Any point-cloud file by its suffix (read_points), and frames written as a cloud of their
valid points (write_frame) with their grid in a header comment."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import numpy as np

from ..frame import Frame
from ._common import _NUMPY_ERRORS, MAX_ARRAY_BYTES, PathLike, _xyz_from
from .kitti import read_kitti_bin, write_kitti_bin
from .npz import _FRAME_KEY, _frame_arrays, _frame_from_arrays, _Npz
from .pcd import read_pcd, write_pcd
from .ply import read_ply, write_ply


def read_points(path: PathLike) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """xyz float32 (N, 3) and the other per-point fields, by suffix:
    .pcd/.ply (every field), .bin (KITTI: intensity), .npy ((N, >=3): column 3 is intensity,
    columns 4.. are returned as ``extra`` (N, k)), .npz (a ``write_frame`` grid file: its valid
    points as ``frame_to_fields``; else an ``xyz`` (N, 3) array plus per-point arrays).
    A file over MAX_ARRAY_BYTES is refused before it is read."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".pcd", ".ply", ".bin", ".npy", ".npz"):
        raise ValueError(
            f"{path}: unknown point-cloud suffix {suffix!r} (expected .pcd .ply .bin .npy .npz)"
        )
    size = os.stat(path).st_size  # a missing file: the usual OSError
    if suffix != ".npz" and size > MAX_ARRAY_BYTES:  # npz members are checked one by one
        raise ValueError(
            f"{path}: {size} bytes, over the limit of {MAX_ARRAY_BYTES} bytes a "
            f"point-cloud file may hold (lidarnn.formats.MAX_ARRAY_BYTES)"
        )
    if suffix == ".pcd":
        return _xyz_from(path, read_pcd(path))
    if suffix == ".ply":
        return _xyz_from(path, read_ply(path))
    if suffix == ".bin":
        a = read_kitti_bin(path)
        return np.ascontiguousarray(a[:, :3]), {"intensity": a[:, 3]}
    if suffix == ".npy":
        with open(path, "rb") as fh:
            if fh.read(6) != b"\x93NUMPY":  # else np.load would also try zip and pickle files
                raise ValueError(f"{path}: not a numpy .npy file (no \\x93NUMPY magic)")
        try:
            a = np.load(path, allow_pickle=False)
        except _NUMPY_ERRORS as e:
            raise ValueError(
                f"{path}: not a plain numpy array file ({type(e).__name__}: {e})"
            ) from None
        if a.ndim != 2 or a.shape[1] < 3 or a.dtype.kind not in "fiu":
            raise ValueError(f"{path}: expected a numeric (N, >=3) array, got {a.dtype} {a.shape}")
        fields = {}
        if a.shape[1] >= 4:
            fields["intensity"] = a[:, 3].copy()
        if a.shape[1] >= 5:
            fields["extra"] = a[:, 4:].copy()
        return np.ascontiguousarray(a[:, :3], dtype=np.float32), fields
    if suffix == ".npz":
        with _Npz(path) as npz:
            return _points_npz(path, npz)
    raise ValueError(
        f"{path}: unknown point-cloud suffix {suffix!r} (expected .pcd .ply .bin .npy .npz)"
    )


def _points_npz(path: PathLike, npz: "_Npz") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    if _FRAME_KEY in npz:
        return frame_to_fields(_frame_from_arrays(path, npz))
    if "xyz" not in npz:
        raise ValueError(f"{path}: npz has neither an 'xyz' array nor a lidarnn frame")
    shape, dtype = npz.shape("xyz")  # every shape checked before any member is read
    if len(shape) != 2 or shape[1] != 3 or dtype.kind not in "fiu":
        raise ValueError(f"{path}: 'xyz' must be a numeric (N, 3) array, got {dtype} {shape}")
    others = [k for k in npz.keys() if k != "xyz"]
    for key in others:
        member_shape, _ = npz.shape(key)
        if len(member_shape) == 0 or member_shape[0] != shape[0]:
            raise ValueError(
                f"{path}: array {key!r} has shape {member_shape}, not one value "
                f"per point ({shape[0]})"
            )
    return npz["xyz"].astype(np.float32), {k: npz[k] for k in others}


def frame_to_fields(
    frame: Frame, organized: bool = False
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """xyz float32 (N, 3) and fields intensity (uint8), ring, column (uint16), stamp_ns (int64)
    of the valid points in storage order (ring, then column); ``organized``: every cell, row-major
    (N = rings * columns), NaN xyz where invalid."""

    def pick(grid: np.ndarray) -> np.ndarray:
        cells = grid.reshape(-1, *grid.shape[2:]) if organized else grid[frame.valid]
        return np.ascontiguousarray(cells)

    fields = {
        "intensity": pick(frame.intensity).astype(np.uint8, copy=False),
        "ring": pick(frame.ring),
        "column": pick(frame.column),
        "stamp_ns": pick(frame.stamp_ns).astype(np.int64, copy=False),
    }
    return pick(frame.xyz).astype(np.float32, copy=False), fields


def file_fields(frame: Frame, organized: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """What a PCD or PLY of the frame holds, the same in both, in the types their readers expect
    (Open3D's tensor reader keeps every field; velodyne_pointcloud publishes the same ones):
    x y z, intensity (float32), ring and column (uint16), time (float32 seconds after the
    frame's start_ns, the stamp the grid comment carries; NaN where no firing reached the cell).
    ``organized``: every cell, NaN points where invalid (rows of ``columns`` cells)."""
    xyz, f = frame_to_fields(frame, organized)
    if organized:
        xyz = np.where(frame.valid.reshape(-1)[:, None], xyz, np.float32(np.nan))
    stamp = f.pop("stamp_ns")
    f["intensity"] = f["intensity"].astype(np.float32)
    f["time"] = np.where(stamp != 0, (stamp - frame.start_ns) * 1e-9, np.nan).astype(np.float32)
    return xyz, f


def write_frame(
    path: PathLike, frame: Frame, fmt: Optional[str] = None, organized: bool = False
) -> None:
    """Writes a frame as ``fmt`` (pcd, ply, bin or npz; None: from the suffix).

    pcd and ply: the valid points with the fields of :func:`file_fields`, and the grid (and the
    frame's start_ns) in a header comment, from which lidarnn reads the frame back cell for cell;
    ``organized`` (pcd): every cell, WIDTH = columns and HEIGHT = rings, as PCL's organized
    clouds; bin: KITTI, intensity / 255 as reflectance; npz: the whole grids and metadata
    (calibration arrays come back as numpy arrays), read back by :func:`read_frame_npz`.
    """
    fmt = (fmt or Path(path).suffix.lstrip(".")).lower()
    if fmt == "npz":
        with open(path, "wb") as f:
            np.savez_compressed(f, **_frame_arrays(frame))
        return
    if organized and fmt != "pcd":
        raise ValueError(f"{path}: an organized cloud is written as PCD only, not {fmt}")
    grid = grid_comment_of(frame)
    if fmt == "pcd":
        xyz, fields = file_fields(frame, organized)
        shape = (frame.columns, frame.rings) if organized else None
        write_pcd(path, xyz, fields, comment=grid, shape=shape)
    elif fmt == "ply":
        write_ply(path, *file_fields(frame), comment=grid)
    elif fmt == "bin":
        xyz, fields = frame_to_fields(frame)
        write_kitti_bin(path, xyz, fields["intensity"] / np.float32(255))
    else:
        raise ValueError(f"{path}: unknown frame format {fmt!r} (expected pcd, ply, bin or npz)")


_GRID_COMMENT = "lidarnn grid"


def grid_comment_of(frame: Frame) -> str:
    """The header comment a frame's PCD/PLY carries: its grid, so that reading the ring and
    column fields back gives the same rings x columns (the last columns may hold no point)."""
    return (
        f"{_GRID_COMMENT} rings={frame.rings} columns={frame.columns} "
        f"split_deg={frame.split_deg:.9g} start_ns={frame.start_ns}"
    )


def read_grid_comment(path: PathLike) -> Optional[dict]:
    """{"rings", "columns", "split_deg", "start_ns"} from a PCD/PLY header written by
    write_frame (start_ns None in files written before it was), else None (any other file, or
    no such comment)."""
    if Path(path).suffix.lower() not in (".pcd", ".ply"):
        return None
    with open(path, "rb") as fh:
        head = fh.read(4096)
    for raw in head.split(b"\n")[:40]:
        line = raw.decode("ascii", "replace").strip().lstrip("#").strip()
        if line.startswith("comment "):
            line = line[len("comment ") :]
        if not line.startswith(_GRID_COMMENT + " "):
            continue
        try:
            values = dict(w.split("=", 1) for w in line[len(_GRID_COMMENT) :].split())
            return {
                "rings": int(values["rings"]),
                "columns": int(values["columns"]),
                "split_deg": float(values.get("split_deg", 0.0)),
                "start_ns": int(values["start_ns"]) if "start_ns" in values else None,
            }
        except (ValueError, KeyError):
            return None
    return None
