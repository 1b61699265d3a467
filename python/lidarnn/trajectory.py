"""Trajectory files: TUM ``stamp tx ty tz qx qy qz qw`` lines, KITTI poses (one 3 x 4 ``[R|t]``
row-major per line, frame i is line i, no stamps) and KITTI ``calib.txt`` (``Tr:`` or
``Tr_velo_to_cam:``, or the raw data's ``R:`` and ``T:``). KITTI ground truth is in the left
camera's frame; with ``Tr`` (LiDAR to camera) it becomes LiDAR poses ``inv(Tr) @ P_cam @ Tr``, as
KISS-ICP's KITTI loader converts it.

Malformed files raise ``ValueError`` naming the file and line (a missing file: ``OSError``).
"""

from __future__ import annotations

import math
import os
import re
from typing import Optional

import numpy as np

#: Largest |R^T R - I| accepted in a pose file's rotation (KITTI's are float32-rounded: ~1e-6).
_ROTATION_TOL = 1e-3


def _quat_from_R(R: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, numerically safe)."""
    m = R
    tr = np.trace(m)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def _R_from_quat(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def write_trajectory(
    path: str | os.PathLike, stamps_ns: np.ndarray, poses: np.ndarray, fmt: str = "tum"
) -> None:
    """TUM: 'stamp_s tx ty tz qx qy qz qw' per line; KITTI: the 3 x 4 [R|t] row-major."""
    if fmt not in ("tum", "kitti"):
        raise ValueError(f"unknown trajectory format {fmt!r}; known: tum, kitti")
    with open(path, "w") as f:
        for s, T in zip(stamps_ns, poses):
            if fmt == "tum":
                q = _quat_from_R(T[:3, :3])
                f.write(f"{_stamp_s(s)} " + " ".join(f"{v:.9f}" for v in (*T[:3, 3], *q)) + "\n")
            else:
                f.write(" ".join(f"{v:.9e}" for v in T[:3, :4].reshape(-1)) + "\n")


def _stamp_s(stamp_ns) -> str:
    """Seconds with 9 decimals, exact for any int64 stamp (a float would round at 1e-7 s)."""
    s = int(stamp_ns)
    sign, s = ("-", -s) if s < 0 else ("", s)
    return f"{sign}{s // 10**9}.{s % 10**9:09d}"


def _data_lines(path: str | os.PathLike):
    """(line number, whitespace-split words) of each line that is not blank or a '#' comment."""
    try:
        with open(path, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                line = line.strip()
                if line and not line.startswith("#"):
                    yield n, line.split()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file") from None


def _numbers(path, n: int, words: list[str], what: str) -> list[float]:
    try:
        v = [float(w) for w in words]
    except ValueError:
        raise ValueError(
            f"{path}:{n}: {what} holds a word that is not a number: {' '.join(words)[:80]!r}"
        ) from None
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f"{path}:{n}: {what} holds a value that is not finite")
    return v


def _check_rotation(path, n: int, T: np.ndarray) -> None:
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > _ROTATION_TOL or np.linalg.det(R) <= 0:
        raise ValueError(
            f"{path}:{n}: the 3 x 3 part is not a rotation (|R^T R - I| = "
            f"{np.abs(R.T @ R - np.eye(3)).max():.3g}, det {np.linalg.det(R):.3g})"
        )


def _parse_stamp_ns(path, n: int, word: str) -> int:
    """A TUM stamp in seconds, to the nanosecond without float rounding."""
    m = re.fullmatch(r"(-?)(\d*)(?:\.(\d*))?", word)
    if m is None or not (m.group(2) or m.group(3)):
        try:  # exponent notation (evo reads any float): as a float
            v = float(word)
        except ValueError:
            raise ValueError(f"{path}:{n}: the stamp {word[:40]!r} is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"{path}:{n}: the stamp is not finite")
        return int(round(v * 1e9))
    ns = int(m.group(2) or 0) * 10**9 + int(((m.group(3) or "") + "000000000")[:9])
    return -ns if m.group(1) else ns


def read_tum(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(stamps_ns, poses (N, 4, 4)) from a TUM file; '#' lines are comments."""
    stamps, poses = [], []
    for n, v in _data_lines(path):
        if len(v) != 8:
            raise ValueError(f"{path}:{n}: a TUM line has 8 numbers, this has {len(v)}")
        stamps.append(_parse_stamp_ns(path, n, v[0]))
        x = _numbers(path, n, v[1:], "the pose")
        if math.hypot(*x[3:7]) < 1e-6:
            raise ValueError(f"{path}:{n}: the quaternion is zero")
        T = np.eye(4)
        T[:3, :3] = _R_from_quat(*x[3:7])
        T[:3, 3] = x[:3]
        poses.append(T)
    return np.array(stamps, dtype=np.int64), np.array(poses).reshape(-1, 4, 4)


def read_kitti_poses(path: str | os.PathLike) -> np.ndarray:
    """(N, 4, 4) poses from a KITTI pose file: 12 numbers per line, the 3 x 4 [R|t] row-major."""
    poses = []
    for n, v in _data_lines(path):
        if len(v) != 12:
            raise ValueError(f"{path}:{n}: a KITTI pose line has 12 numbers, this has {len(v)}")
        T = np.eye(4)
        T[:3, :4] = np.reshape(_numbers(path, n, v, "the pose"), (3, 4))
        _check_rotation(path, n, T)
        poses.append(T)
    return np.array(poses).reshape(-1, 4, 4)


def read_kitti_calib(path: str | os.PathLike) -> np.ndarray:
    """Tr (4 x 4, LiDAR to camera 0) from a KITTI calib.txt: its ``Tr:`` line (12 numbers, 3 x 4
    row-major; also named ``Tr_velo_to_cam``), or the raw data's calib_velo_to_cam.txt ``R:``
    (9) and ``T:`` (3) lines."""
    rows: dict[str, tuple[int, list[str]]] = {}
    for n, v in _data_lines(path):
        key = v[0].rstrip(":")
        if v[0].endswith(":") and key not in rows:
            rows[key] = (n, v[1:])
    Tr = np.eye(4)
    for key in ("Tr", "Tr_velo_to_cam"):
        if key in rows:
            n, v = rows[key]
            if len(v) != 12:
                raise ValueError(f"{path}:{n}: {key} has 12 numbers (3 x 4), this has {len(v)}")
            Tr[:3, :4] = np.reshape(_numbers(path, n, v, key), (3, 4))
            break
    else:
        if "R" not in rows or "T" not in rows:
            raise ValueError(
                f"{path}: no 'Tr:' line (nor 'Tr_velo_to_cam:', nor 'R:' and 'T:'); "
                f"keys seen: {', '.join(rows) or 'none'}"
            )
        (n, r), (m, t) = rows["R"], rows["T"]
        if len(r) != 9 or len(t) != 3:
            bad, got, want = (n, len(r), 9) if len(r) != 9 else (m, len(t), 3)
            raise ValueError(f"{path}:{bad}: expected {want} numbers, this line has {got}")
        Tr[:3, :3] = np.reshape(_numbers(path, n, r, "R"), (3, 3))
        Tr[:3, 3] = _numbers(path, m, t, "T")
    _check_rotation(path, n, Tr)
    return Tr


def kitti_camera_to_lidar(poses_cam: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """KITTI ground truth (camera 0 poses in the first camera frame) as LiDAR poses in the first
    LiDAR frame: inv(Tr) @ P_cam @ Tr, Tr mapping LiDAR points into the camera."""
    return np.linalg.inv(Tr) @ np.asarray(poses_cam, dtype=np.float64) @ Tr


def read_trajectory(
    path: str | os.PathLike, stamps_ns: Optional[np.ndarray] = None
) -> tuple[Optional[np.ndarray], np.ndarray]:
    """(stamps_ns or None, poses (N, 4, 4)) from a TUM (8 columns) or KITTI (12) file, told
    apart by the first data line. KITTI poses have no stamps: ``stamps_ns`` (one per line, as
    from KITTI's times.txt) gives them some; a TUM file has its own."""
    first = next(_data_lines(path), None)
    if first is None:
        raise ValueError(f"{path}: no pose in the file")
    n, words = first
    if len(words) == 8:
        if stamps_ns is not None:
            raise ValueError(f"{path}: a TUM file has its own stamps; stamps_ns is for KITTI files")
        return read_tum(path)
    if len(words) == 12:
        poses = read_kitti_poses(path)
        if stamps_ns is None:
            return None, poses
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        if stamps_ns.shape != (len(poses),):
            raise ValueError(f"{path}: {len(poses)} poses but {stamps_ns.size} stamps given")
        return stamps_ns, poses
    raise ValueError(
        f"{path}:{n}: {len(words)} columns: neither TUM (8: stamp tx ty tz qx qy qz "
        f"qw) nor KITTI (12: a 3 x 4 pose)"
    )


def load_ground_truth(
    path: Optional[str | os.PathLike], calib: Optional[str | os.PathLike] = None
) -> Optional[tuple[Optional[np.ndarray], np.ndarray]]:
    """The CLI's ``--ground-truth`` (TUM or KITTI) and ``--calib`` (KITTI's calib.txt, turning
    camera poses into LiDAR poses): (stamps_ns or None, poses), or None without a file."""
    if path is None:
        if calib is not None:
            raise ValueError("--calib converts a KITTI ground truth: give it with --ground-truth")
        return None
    stamps_ns, poses = read_trajectory(path)
    if calib is not None:
        if stamps_ns is not None:
            raise ValueError(f"--calib is for a KITTI ground truth (camera frame); {path} is TUM")
        poses = kitti_camera_to_lidar(poses, read_kitti_calib(calib))
    return stamps_ns, poses
