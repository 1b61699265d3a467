"""Trajectories against ground truth: the files people have (TUM, KITTI poses and calib.txt),
the metrics evo and the KITTI devkit compute, and a results folder like KISS-ICP's.

* Files: TUM ``stamp tx ty tz qx qy qz qw`` lines; KITTI poses, one 3 x 4 ``[R|t]`` row-major per
  line (frame i is line i, no stamps); KITTI ``calib.txt`` (``Tr:`` or ``Tr_velo_to_cam:``, or
  the raw data's ``R:`` and ``T:``). KITTI ground truth is in the left camera's frame; with
  ``Tr`` (LiDAR to camera) it becomes LiDAR poses ``inv(Tr) @ P_cam @ Tr``, as KISS-ICP's KITTI
  loader converts it.
* Association: by stamps when both sides have them (nearest within 20 ms), else by index when
  the counts match.
* Metrics (``evaluate``): evo_ape's translation APE after an SE(3) Umeyama alignment (``-a``),
  evo_rpe's translation and angle RPE at a delta of 1 frame, with evo's statistics (rmse, mean,
  median, std, min, max), and the KITTI devkit's segment errors (evaluate_odometry.cpp: 100 ...
  800 m from every 10th frame) when the path holds a 100 m segment.

Malformed files raise ``ValueError`` naming the file and line (a missing file: ``OSError``).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Optional

import numpy as np

#: Nearest ground-truth stamp accepted for an estimated pose (the simulator's poses are at the
#: 0 deg crossing, a frame's stamp is its first firing: at most one firing, 55.5 us, apart).
MAX_STAMP_DIFF_NS = 20_000_000
#: The KITTI devkit's segment lengths (m) and the frames between segment starts (1 s at 10 Hz).
KITTI_LENGTHS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
KITTI_STEP_FRAMES = 10
#: Largest |R^T R - I| accepted in a pose file's rotation (KITTI's are float32-rounded: ~1e-6).
_ROTATION_TOL = 1e-3

# ---- trajectory files -------------------------------------------------------------------------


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


# ---- association ------------------------------------------------------------------------------


def associate(
    stamps_ns: np.ndarray, gt_stamps_ns: np.ndarray, max_diff_ns: int = MAX_STAMP_DIFF_NS
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (estimate, ground truth) with the nearest ground-truth stamp within
    max_diff_ns."""
    stamps_ns, gt_stamps_ns = np.asarray(stamps_ns), np.asarray(gt_stamps_ns)
    if gt_stamps_ns.size == 0 or stamps_ns.size == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    if gt_stamps_ns.size == 1:
        pick = np.zeros(stamps_ns.size, dtype=np.intp)
    else:
        gi = np.clip(np.searchsorted(gt_stamps_ns, stamps_ns), 1, len(gt_stamps_ns) - 1)
        left = gt_stamps_ns[gi - 1]
        pick = np.where(
            np.abs(stamps_ns - left) <= np.abs(gt_stamps_ns[gi] - stamps_ns), gi - 1, gi
        )
    ok = np.abs(gt_stamps_ns[pick] - stamps_ns) <= max_diff_ns
    return np.nonzero(ok)[0], pick[ok]


def associate_poses(
    stamps_ns: Optional[np.ndarray], n_poses: int, gt_stamps_ns: Optional[np.ndarray], n_gt: int
) -> tuple[np.ndarray, np.ndarray, str]:
    """(estimate indices, ground-truth indices, "stamps" or "index"): by stamps when both sides
    have them, else frame i <-> pose i when the counts match (KITTI poses have no stamps)."""
    if stamps_ns is not None and gt_stamps_ns is not None:
        if np.any(np.diff(gt_stamps_ns) < 0):
            i = int(np.argmax(np.diff(gt_stamps_ns) < 0))
            raise ValueError(
                f"ground-truth stamps go back in time at pose {i + 1} "
                f"({gt_stamps_ns[i] * 1e-9:.9f} -> {gt_stamps_ns[i + 1] * 1e-9:.9f} s)"
            )
        ei, gi = associate(stamps_ns, gt_stamps_ns)
        if ei.size < 2:
            raise ValueError(
                f"{ei.size} of {n_poses} estimated poses have a ground-truth stamp within "
                f"{MAX_STAMP_DIFF_NS / 1e6:g} ms (need 2): estimates "
                f"{_span_s(stamps_ns)}, ground truth {_span_s(gt_stamps_ns)}"
            )
        return ei, gi, "stamps"
    if n_poses != n_gt:
        side = "the ground truth has" if gt_stamps_ns is None else "the estimate has"
        raise ValueError(
            f"{side} no stamps, so poses pair by index, which needs equal counts: "
            f"{n_poses} estimated poses, {n_gt} ground-truth poses"
        )
    if n_poses < 2:
        raise ValueError(f"{n_poses} poses: the metrics need at least 2")
    idx = np.arange(n_poses)
    return idx, idx, "index"


def _span_s(stamps_ns: np.ndarray) -> str:
    s = np.asarray(stamps_ns)
    return "none" if s.size == 0 else f"{s.min() * 1e-9:.3f} to {s.max() * 1e-9:.3f} s"


# ---- metrics ----------------------------------------------------------------------------------


def umeyama_rigid(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rigid T minimising sum |T src - dst|^2 (Umeyama without scale: evo_ape -a)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    H = (src - mu_s).T @ (dst - mu_d)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mu_d - R @ mu_s
    return T


def _stats(err: np.ndarray) -> dict[str, float]:
    """evo's statistics of an error array (std: the population's, as numpy's default)."""
    return {
        "rmse": float(np.sqrt(np.mean(err**2))),
        "mean": float(np.mean(err)),
        "median": float(np.median(err)),
        "std": float(np.std(err)),
        "min": float(np.min(err)),
        "max": float(np.max(err)),
    }


def _angle_rad(R: np.ndarray) -> np.ndarray:
    """Rotation angles of (..., 3, 3) matrices; atan2 keeps small angles exact where the
    devkit's acos((trace - 1) / 2) loses them near 0."""
    v = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    c = (np.trace(R, axis1=-2, axis2=-1) - 1) / 2
    return np.arctan2(np.linalg.norm(v, axis=-1) / 2, c)


def _relative(P: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    return np.linalg.inv(P[i]) @ P[j]


def ape_translation(E: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Per pose |p_est - p_gt| (m) after the SE(3) Umeyama alignment of the estimate."""
    A = umeyama_rigid(E[:, :3, 3], G[:, :3, 3])
    return np.linalg.norm(E[:, :3, 3] @ A[:3, :3].T + A[:3, 3] - G[:, :3, 3], axis=1)


def rpe(E: np.ndarray, G: np.ndarray, delta: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """evo_rpe's errors (translation m, angle deg) of every pair (i, i + delta):
    E_i = (G_i^-1 G_{i+d})^-1 (E_i^-1 E_{i+d})."""
    i = np.arange(len(E) - delta)
    err = np.linalg.inv(_relative(G, i, i + delta)) @ _relative(E, i, i + delta)
    return np.linalg.norm(err[:, :3, 3], axis=1), np.degrees(_angle_rad(err[:, :3, :3]))


def path_lengths_m(G: np.ndarray) -> np.ndarray:
    """Distance travelled from the first pose to each (the devkit's trajectoryDistances)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1))])


def segment_errors(E: np.ndarray, G: np.ndarray, lengths_m, step_frames: int) -> dict:
    """The KITTI devkit's calcSequenceErrors: from every step_frames-th frame f and each length
    L, the first frame l whose ground-truth distance exceeds dist[f] + L; the error pose
    (E_f^-1 E_l)^-1 (G_f^-1 G_l); its translation norm / L (m/m) and angle / L (rad/m).
    Returns arrays first, length_m, t_err, r_err (segments past the end are left out)."""
    dist = path_lengths_m(G)
    L = np.asarray(lengths_m, dtype=np.float64)
    f = np.repeat(np.arange(0, len(G), step_frames), L.size)
    seg = np.tile(L, f.size // L.size)
    last = np.searchsorted(dist, dist[f] + seg, side="right")
    keep = last < len(G)
    f, seg, last = f[keep], seg[keep], last[keep]
    err = np.linalg.inv(_relative(E, f, last)) @ _relative(G, f, last)
    return {
        "first": f,
        "length_m": seg,
        "t_err": np.linalg.norm(err[:, :3, 3], axis=1) / seg,
        "r_err": _angle_rad(err[:, :3, :3]) / seg,
    }


def kitti_metrics(E: np.ndarray, G: np.ndarray) -> tuple[Optional[dict], Optional[str]]:
    """(the devkit's averages over all segments, None) or (None, why there are none). The
    devkit's stats.txt holds translation_pct / 100 and rotation in rad/m; KISS-ICP and the
    KITTI table print % and deg/m; papers often deg/100 m."""
    s = segment_errors(E, G, KITTI_LENGTHS_M, KITTI_STEP_FRAMES)
    if s["t_err"].size == 0:
        return None, (
            f"the ground-truth path is {path_lengths_m(G)[-1]:.1f} m: no segment of "
            f"{KITTI_LENGTHS_M[0]:.0f} m from any {KITTI_STEP_FRAMES}th frame"
        )

    def summary(m):
        r = float(np.degrees(np.mean(s["r_err"][m])))
        return {
            "translation_pct": float(100 * np.mean(s["t_err"][m])),
            "rotation_deg_per_m": r,
            "rotation_deg_per_100m": 100 * r,
            "segments": int(m.sum()),
        }

    out = summary(np.ones(s["t_err"].size, dtype=bool))
    out["by_length"] = [
        {"length_m": L, **summary(s["length_m"] == L)}
        for L in KITTI_LENGTHS_M
        if np.any(s["length_m"] == L)
    ]
    return out, None


def evaluate(
    stamps_ns: Optional[np.ndarray],
    poses: np.ndarray,
    gt_stamps_ns: Optional[np.ndarray],
    gt_poses: np.ndarray,
) -> dict:
    """APE / RPE as evo computes them and the KITTI devkit's errors, as one JSON-able dict:
    frames, associated_by, path_m, ape_m, rpe_m, rpe_deg (each {rmse, mean, median, std, min,
    max}), kitti ({translation_pct, rotation_deg_per_m, rotation_deg_per_100m, segments,
    by_length}, or None and kitti_note saying why), and the short-drive summary the benchmarks
    track: ate_m (= ape_m rmse) and drift_pct, the devkit's translation error over one segment
    length (drift_segment_m = min(100 m, half the path)) from every frame."""
    poses, gt_poses = np.asarray(poses, dtype=np.float64), np.asarray(gt_poses, dtype=np.float64)
    ei, gi, by = associate_poses(stamps_ns, len(poses), gt_stamps_ns, len(gt_poses))
    E, G = poses[ei], gt_poses[gi]
    ape = _stats(ape_translation(E, G))
    rpe_m, rpe_deg = rpe(E, G)
    kitti, note = kitti_metrics(E, G)
    path_m = float(path_lengths_m(G)[-1])
    seg = min(KITTI_LENGTHS_M[0], path_m / 2)
    drift = segment_errors(E, G, [seg], 1)["t_err"] if seg > 0 else np.zeros(0)
    out = {
        "frames": int(ei.size),
        "associated_by": by,
        "path_m": path_m,
        "ape_m": ape,
        "rpe_m": _stats(rpe_m),
        "rpe_deg": _stats(rpe_deg),
        "kitti": kitti,
        "ate_m": ape["rmse"],
        "drift_pct": float(100 * np.mean(drift)) if drift.size else None,
        "drift_segment_m": float(seg),
    }
    if note:
        out["kitti_note"] = note
    return out


def accuracy_lines(acc: dict, against: str) -> list[str]:
    """What ``lidarnn odometry`` prints of ``evaluate``'s dict (no rich markup in it)."""
    a, t, r = acc["ape_m"], acc["rpe_m"], acc["rpe_deg"]
    lines = [
        f"accuracy vs {against} ({acc['frames']} poses paired by {acc['associated_by']}, "
        f"{acc['path_m']:.1f} m path):",
        f"  APE (aligned SE(3)): rmse {a['rmse']:.3f} m, mean {a['mean']:.3f}, median "
        f"{a['median']:.3f}, max {a['max']:.3f} m",
        f"  RPE per frame: translation rmse {t['rmse'] * 1e3:.1f} mm (mean "
        f"{t['mean'] * 1e3:.1f}, max {t['max'] * 1e3:.1f}), rotation rmse "
        f"{r['rmse'] * 1e3:.0f} mdeg (mean {r['mean'] * 1e3:.0f}, max {r['max'] * 1e3:.0f})",
    ]
    k = acc["kitti"]
    if k:
        lines.append(
            f"  KITTI: translation {k['translation_pct']:.3f} %, rotation "
            f"{k['rotation_deg_per_100m']:.4f} deg/100 m ({k['segments']} segments "
            f"of 100-800 m)"
        )
    else:
        lines.append(f"  KITTI: none ({acc.get('kitti_note', '')})")
    if acc["drift_pct"] is not None:
        lines.append(
            f"  drift {acc['drift_pct']:.2f} % over {acc['drift_segment_m']:.0f} m segments"
        )
    return lines


# ---- results folder ---------------------------------------------------------------------------


def results_name(source: str | os.PathLike) -> str:
    """A run's name from its input, as KISS-ICP names its result files: a file's stem
    ("drive.pcap" -> "drive"), a folder's name, the sequence for a KITTI velodyne folder
    ("sequences/00/velodyne/" -> "00"); a live URI in file-name characters."""
    text = str(source)
    if "://" in text:
        return re.sub(r"[^A-Za-z0-9._-]+", "_", text.replace("://", "_")).strip("_") or "run"
    p = Path(text)
    name = p.name if (text.endswith(("/", os.sep)) or p.is_dir()) else p.stem
    if name == "velodyne" and p.parent.name:
        name = p.parent.name
    return name or "run"


def _yaml_scalar(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return ".nan"
        return repr(v) if math.isfinite(v) else ".inf" if v > 0 else "-.inf"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml_scalar(x) for x in v) + "]"
    return json.dumps(str(v))  # a JSON string is a YAML double-quoted scalar


def _yaml_lines(d: dict, indent: str = "") -> list[str]:
    """Plain block YAML of a dict of scalars, lists and dicts (PyYAML is not a dependency)."""
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += [f"{indent}{k}:"] + _yaml_lines(v, indent + "  ")
        else:
            out.append(f"{indent}{k}: {_yaml_scalar(v)}")
    return out


def _jsonable(v):
    """Non-finite floats as null (json.dumps would write NaN, which JSON does not have)."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.integer, np.bool_)):
        return v.item()
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def write_results(
    directory: str | os.PathLike,
    name: str,
    stamps_ns: np.ndarray,
    poses: np.ndarray,
    config: dict,
    summary: dict,
    gt: Optional[tuple[Optional[np.ndarray], np.ndarray]] = None,
) -> list[str]:
    """A results folder like KISS-ICP's: <name>_poses_tum.txt, <name>_poses_kitti.txt,
    <name>_poses.npy, <name>_stamps.txt (seconds, 9 decimals, one per line),
    <name>_config.yaml, <name>_summary.json; with ``gt`` (stamps or None, poses) also the ground
    truth paired with the frames, <name>_gt_poses_tum.txt / _kitti.txt, so that evo_ape and the
    KITTI devkit read the pair as they are. Returns the paths written."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    base = d / name
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    written = []

    def path(suffix):
        written.append(str(base) + suffix)
        return written[-1]

    write_trajectory(path("_poses_tum.txt"), stamps_ns, poses, "tum")
    write_trajectory(path("_poses_kitti.txt"), stamps_ns, poses, "kitti")
    np.save(path("_poses.npy"), np.asarray(poses, dtype=np.float64))
    Path(path("_stamps.txt")).write_text("".join(_stamp_s(s) + "\n" for s in stamps_ns))
    Path(path("_config.yaml")).write_text("\n".join(_yaml_lines(config)) + "\n")
    if gt is not None:
        ei, gi, _ = associate_poses(stamps_ns, len(poses), gt[0], len(gt[1]))
        write_trajectory(path("_gt_poses_tum.txt"), stamps_ns[ei], gt[1][gi], "tum")
        write_trajectory(path("_gt_poses_kitti.txt"), stamps_ns[ei], gt[1][gi], "kitti")
    Path(path("_summary.json")).write_text(
        json.dumps(_jsonable(summary), indent=2, allow_nan=False) + "\n"
    )
    return written
