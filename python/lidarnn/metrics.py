"""Trajectory metrics: evo_ape's translation APE after an SE(3) Umeyama alignment (``-a``),
evo_rpe's translation and angle RPE, evo's statistics (rmse, mean, median, std, min, max), and
the KITTI devkit's segment errors (evaluate_odometry.cpp: 100 ... 800 m from every 10th frame).
Each takes estimated and ground-truth poses already paired (``lidarnn.evaluation.evaluate``
pairs them)."""

from __future__ import annotations

from typing import Optional

import numpy as np

#: The KITTI devkit's segment lengths (m) and the frames between segment starts (1 s at 10 Hz).
KITTI_LENGTHS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
KITTI_STEP_FRAMES = 10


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
