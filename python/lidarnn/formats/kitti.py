"""KITTI velodyne .bin: float32 x y z reflectance per point."""

from __future__ import annotations

import os

import numpy as np

from ._common import PathLike, _check_xyz


def write_kitti_bin(path: PathLike, xyz, intensity) -> None:
    """KITTI velodyne .bin: float32 x y z reflectance per point (KITTI's reflectance is 0..1)."""
    xyz = _check_xyz(xyz)
    intensity = np.asarray(intensity)
    if intensity.shape != (len(xyz),) or intensity.dtype.kind not in "fiub":
        raise ValueError(
            f"intensity must be numeric ({len(xyz)},), got {intensity.dtype} {intensity.shape}"
        )
    np.column_stack([xyz, intensity]).astype("<f4").tofile(path)


def read_kitti_bin(path: PathLike) -> np.ndarray:
    """(N, 4) float32 x y z reflectance."""
    with open(path, "rb") as fh:  # read straight into the array: no bytes copy (a 2 MB scan)
        size = os.fstat(fh.fileno()).st_size
        if size % 16:
            raise ValueError(
                f"{path}: {size} bytes is not a whole number of KITTI points "
                f"(4 float32 = 16 bytes each)"
            )
        a = np.fromfile(fh, dtype="<f4", count=size // 4)
    if a.size * 4 != size:
        raise ValueError(f"{path}: read {a.size * 4} of its {size} bytes")
    return a.reshape(-1, 4).astype(np.float32, copy=False)
