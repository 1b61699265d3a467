"""Point-cloud files people use with LiDAR: PCD v0.7, PLY, KITTI .bin and numpy .npy/.npz.

numpy only. Readers return plain arrays, one per field, in file order; malformed input raises
``ValueError`` naming the file and what is wrong (a missing file raises the usual ``OSError``).

* PCD: ``ascii``, ``binary`` and ``binary_compressed`` (LZF, column-major) are read; ascii and
  binary are written. Types F4 F8 U1 U2 U4 U8 I1 I2 I4 I8, COUNT > 1 gives (N, COUNT) arrays;
  PCL's ``_`` padding fields are skipped. Organized PCDs (HEIGHT > 1) are read flat.
* PLY: ``ascii``, ``binary_little_endian`` and ``binary_big_endian`` vertex elements are read;
  ascii and binary_little_endian are written. PLY has no 64-bit integers, so those are refused.
* KITTI .bin: float32 x y z reflectance per point.
* Frames: ``write_frame`` writes a :class:`~lidarnn.frame.Frame` as a cloud (pcd, ply, bin) or,
  as npz, its whole grids; ``read_frame_npz`` reads the npz back.

Sizes a file declares are checked before anything is allocated for them: compressed data (npz
members, PCD ``binary_compressed``) may expand to at most :data:`MAX_ARRAY_BYTES` per file, and
only the npz members a reader uses are decompressed.
"""

from __future__ import annotations

from ._common import MAX_ARRAY_BYTES, PathLike
from .kitti import read_kitti_bin, write_kitti_bin
from .npz import _frame_arrays, read_archive, read_frame_npz, write_archive  # noqa: F401 - tests
from .pcd import _lzf_decompress, read_pcd, write_pcd  # noqa: F401 - tests
from .ply import read_ply, write_ply
from .points import frame_to_fields, grid_comment_of, read_grid_comment, read_points, write_frame

__all__ = [
    "MAX_ARRAY_BYTES",
    "PathLike",
    "frame_to_fields",
    "grid_comment_of",
    "read_archive",
    "read_frame_npz",
    "read_grid_comment",
    "read_kitti_bin",
    "read_pcd",
    "read_ply",
    "read_points",
    "write_archive",
    "write_frame",
    "write_kitti_bin",
    "write_pcd",
    "write_ply",
]
