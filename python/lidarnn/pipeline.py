"""The odometry pipeline as the CLI runs it: decode -> convert -> cache -> transform -> search ->
ICP -> base decision for every frame of a source, with per-stage timing, trajectory files (TUM,
KITTI; readable by evo) and an accuracy report against ground truth."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from . import _core
from .io import Stream
from .io import open as open_source
from .odometry import STAGES, FrameResult, Odometry, frame_stamp_ns, poses_of, stamps_of


@dataclass
class Run:
    results: list[FrameResult] = field(default_factory=list)
    frames_read: int = 0
    skipped_incomplete: int = 0
    latency_ms: list[float] = field(default_factory=list)  # frame handed out -> pose out
    period_ms: float = 0.0          # sensor period (median frame interval)
    stats: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    wall_s: float = 0.0
    guessed: int = 0    # frames given a guess from the prior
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
            v = np.array([sum(r.ms.get(k, 0.0) for k in STAGES) if s == "total" else
                          r.ms.get(s, 0.0) for r in rows])
            if v.size:
                out[s] = {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)),
                          "mean": float(v.mean())}
        return out

    @property
    def reprojected(self) -> int:
        """Frames re-projected onto the first frame's grid (their own grid differed)."""
        return sum(r.reprojected for r in self.results)

    def flag_counts(self) -> dict[str, int]:
        """Flagged frames by reason."""
        out: dict[str, int] = {}
        for r in self.results:
            if not r.ok:
                out[r.flag] = out.get(r.flag, 0) + 1
        return out

    def deadline_misses(self) -> int:
        """Frames whose processing (decode to pose) took longer than the sensor period."""
        if not self.period_ms:
            return 0
        return int(sum(sum(r.ms.get(k, 0.0) for k in STAGES) > self.period_ms
                       for r in self.results))


class Prior:
    """A motion prior from another source (wheel odometry, an IMU, GNSS): sensor poses
    ``T_world_sensor`` (N, 4, 4) at increasing stamps, in any world frame. ``motion(t0, t1)`` is
    the sensor's motion between two stamps, each pose interpolated on the constant twist between
    its neighbours (the odometry's own model); None outside the prior's span."""

    def __init__(self, stamps_ns: np.ndarray, poses: np.ndarray):
        self.stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        self.poses = np.asarray(poses, dtype=np.float64)
        if self.poses.ndim != 3 or self.poses.shape[1:] != (4, 4) or len(self.poses) != len(self.stamps_ns):
            raise ValueError(f"a prior needs N stamps and (N, 4, 4) poses, got {self.stamps_ns.shape} "
                             f"and {self.poses.shape}")
        if len(self.stamps_ns) < 2 or np.any(np.diff(self.stamps_ns) <= 0):
            raise ValueError("a prior needs at least two poses at strictly increasing stamps")
        # the core's icp::rigid_violation over all poses at once, so that an unusable prior
        # fails here, not in the middle of a run
        R = np.where(np.isfinite(self.poses), self.poses, 0.0)[:, :3, :3]  # NaN: no det warning
        rigid = (np.isfinite(self.poses).all(axis=(1, 2))
                 & np.all(self.poses[:, 3] == [0, 0, 0, 1], axis=1)
                 & (np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2)) <= 1e-6)
                 & (np.linalg.det(R) > 0))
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


def run(source: str | os.PathLike | Stream, config: Optional[dict] = None, sensor: str = "auto",
        reader_options: Optional[dict] = None, complete_only: bool = True,
        max_frames: Optional[int] = None,
        on_frame: Optional[Callable[[FrameResult], None]] = None,
        prior: Optional[Prior] = None) -> Run:
    """Runs the odometry over a source (a path or URI, or an open ``Stream``: a live one opened
    before its sender starts). Incomplete frames (the partial first and last revolutions, by
    default) are skipped and counted. ``prior``: each frame after the first is guessed at the
    last pose moved by the prior's motion between the two frames' stamps (``Odometry.register``'s
    ``T_guess``); frames outside its span are predicted as without one, and counted."""
    stream = (open_source(source, sensor=sensor, **(reader_options or {}))
              if isinstance(source, (str, os.PathLike)) else source)
    # the library's rule and the run's agree: partial sweeps are registered only when asked for
    config = {"include_incomplete": not complete_only, **(config or {})}
    grid = getattr(stream, "grid_hint", lambda: None)()
    if grid == "uniform" and "metric" not in config:
        # rows of its own choosing leave cells without grid neighbours, so no normal: a
        # ring-less cloud is matched point to point (measured: docs/sequences.md)
        config["metric"] = "point_to_point"
    odom = Odometry(**config)
    out = Run()
    it = iter(stream)
    t_start = time.perf_counter()
    while max_frames is None or len(out.results) < max_frames:
        t0 = time.perf_counter()
        frame = next(it, None)
        t_ready = time.perf_counter()
        if frame is None:
            break
        out.frames_read += 1
        if complete_only and not frame.meta.get("complete", True):
            out.skipped_incomplete += 1
            continue
        guess = None
        if prior is not None and out.results:
            last = out.results[-1]
            delta = prior.motion(last.stamp_ns, frame_stamp_ns(frame))
            if delta is None:
                out.unguessed += 1
            else:
                guess = last.T_world_sensor @ delta
                out.guessed += 1
        res = odom.register_frame(frame, guess)
        t_done = time.perf_counter()
        convert_ms = res.ms.get("convert", 0.0)
        res.ms["decode"] = max(0.0, (t_ready - t0) * 1e3 - convert_ms)
        out.latency_ms.append((t_done - t_ready) * 1e3)
        out.results.append(res)
        if on_frame:
            on_frame(res)
    out.wall_s = time.perf_counter() - t_start
    st = out.stamps_ns
    if st.size > 1:
        out.period_ms = float(np.median(np.diff(st))) * 1e-6
    out.stats = stream.stats()
    out.cache = odom.cache_stats()
    return out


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
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def write_trajectory(path: str | os.PathLike, stamps_ns: np.ndarray, poses: np.ndarray,
                     fmt: str = "tum") -> None:
    """TUM: 'stamp_s tx ty tz qx qy qz qw' per line; KITTI: the 3 x 4 [R|t] row-major."""
    with open(path, "w") as f:
        for s, T in zip(stamps_ns, poses):
            if fmt == "tum":
                q = _quat_from_R(T[:3, :3])
                f.write(f"{int(s) // 10**9}.{int(s) % 10**9:09d} "
                        + " ".join(f"{v:.9f}" for v in (*T[:3, 3], *q)) + "\n")
            elif fmt == "kitti":
                f.write(" ".join(f"{v:.9e}" for v in T[:3, :4].reshape(-1)) + "\n")
            else:
                raise ValueError(f"unknown trajectory format {fmt!r}; known: tum, kitti")


def read_tum(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(stamps_ns, poses (N, 4, 4)) from a TUM file; '#' lines are comments."""
    stamps, poses = [], []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            v = line.split()
            if len(v) != 8:
                raise ValueError(f"{path}:{n}: a TUM line has 8 numbers, this has {len(v)}")
            sec, _, frac = v[0].partition(".")
            stamps.append(int(sec) * 10**9 + int((frac + "000000000")[:9]))
            T = np.eye(4)
            T[:3, :3] = _R_from_quat(*map(float, v[4:8]))
            T[:3, 3] = list(map(float, v[1:4]))
            poses.append(T)
    return np.array(stamps, dtype=np.int64), np.array(poses).reshape(-1, 4, 4)


# ---- accuracy -----------------------------------------------------------------------------------

def associate(stamps_ns: np.ndarray, gt_stamps_ns: np.ndarray, max_diff_ns: int = 20_000_000
              ) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (estimate, ground truth) with the nearest ground-truth stamp within
    max_diff_ns (the simulator's poses are at the 0 deg crossing, a frame's stamp is its first
    firing: at most one firing, 55.5 us, apart)."""
    gi = np.clip(np.searchsorted(gt_stamps_ns, stamps_ns), 1, len(gt_stamps_ns) - 1)
    left = gt_stamps_ns[gi - 1]
    pick = np.where(np.abs(stamps_ns - left) <= np.abs(gt_stamps_ns[gi] - stamps_ns), gi - 1, gi)
    ok = np.abs(gt_stamps_ns[pick] - stamps_ns) <= max_diff_ns
    return np.nonzero(ok)[0], pick[ok]


def _umeyama_rigid(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rigid T minimising sum |T src - dst|^2 (no scale)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    H = (src - mu_s).T @ (dst - mu_d)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mu_d - R @ mu_s
    return T


def evaluate(stamps_ns: np.ndarray, poses: np.ndarray, gt_stamps_ns: np.ndarray,
             gt_poses: np.ndarray) -> dict:
    """ATE (RMSE after a rigid alignment, m), RTE per frame (m, deg) and drift (% of distance
    over segments of min(100 m, half the path))."""
    ei, gi = associate(stamps_ns, gt_stamps_ns)
    if ei.size < 2:
        raise ValueError("fewer than two estimated poses match a ground-truth stamp")
    E, G = poses[ei], gt_poses[gi]
    A = _umeyama_rigid(E[:, :3, 3], G[:, :3, 3])
    ate = np.sqrt(np.mean(np.sum(((A[:3, :3] @ E[:, :3, 3].T).T + A[:3, 3] - G[:, :3, 3]) ** 2, 1)))
    rel_t, rel_r = [], []
    for i in range(len(E) - 1):
        dE = np.linalg.inv(E[i]) @ E[i + 1]
        dG = np.linalg.inv(G[i]) @ G[i + 1]
        err = np.linalg.inv(dG) @ dE
        rel_t.append(np.linalg.norm(err[:3, 3]))
        rel_r.append(np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1))))
    step = np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1)
    dist = np.concatenate([[0], np.cumsum(step)])
    seg = min(100.0, dist[-1] / 2)
    drift = []
    if seg > 0:
        for i in range(len(G)):
            j = np.searchsorted(dist, dist[i] + seg)
            if j >= len(G):
                break
            dE = np.linalg.inv(E[i]) @ E[j]
            dG = np.linalg.inv(G[i]) @ G[j]
            drift.append(np.linalg.norm((np.linalg.inv(dG) @ dE)[:3, 3]) / (dist[j] - dist[i]))
    return {"frames": int(ei.size), "path_m": float(dist[-1]), "ate_m": float(ate),
            "rte_m_per_frame": float(np.mean(rel_t)), "rte_deg_per_frame": float(np.mean(rel_r)),
            "drift_pct": float(100 * np.mean(drift)) if drift else float("nan"),
            "drift_segment_m": float(seg)}


# ---- plot ---------------------------------------------------------------------------------------

def plot(path: str | os.PathLike, run_: Run, gt: Optional[tuple[np.ndarray, np.ndarray]] = None,
         title: str = "") -> None:
    """Top view of the trajectory (with ground truth), per-stage time, NN-distance histogram."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(16, 5))
    P = run_.poses
    if gt is not None:
        ei, gi = associate(run_.stamps_ns, gt[0])
        G = gt[1][gi]
        if ei.size:
            G = np.linalg.inv(G[0]) @ G if np.allclose(P[ei[0]], np.eye(4)) else G
            ax[0].plot(G[:, 0, 3], G[:, 1, 3], "k--", label="ground truth")
    ax[0].plot(P[:, 0, 3], P[:, 1, 3], "-", color="tab:blue", label="lidarnn")
    bases = np.array([r.base for r in run_.results])
    ax[0].plot(P[bases, 0, 3], P[bases, 1, 3], "o", ms=3, color="tab:orange", label="base frames")
    flagged = np.array([not r.ok for r in run_.results])
    if flagged.any():
        ax[0].plot(P[flagged, 0, 3], P[flagged, 1, 3], "x", color="red", label="flagged")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].set_xlabel("x (m)")
    ax[0].set_ylabel("y (m)")
    ax[0].set_title("trajectory, top view")
    ax[0].legend()
    table = run_.stage_table()
    stages = [s for s in STAGES if s in table]
    ax[1].barh(stages, [table[s]["median"] for s in stages], color="tab:blue", label="median")
    ax[1].barh(stages, [table[s]["p99"] - table[s]["median"] for s in stages],
               left=[table[s]["median"] for s in stages], color="tab:gray", alpha=0.5,
               label="to p99")
    ax[1].invert_yaxis()
    ax[1].set_xlabel("ms per frame")
    ax[1].set_title(f"stages (total median {table.get('total', {}).get('median', 0):.1f} ms)")
    ax[1].legend()
    d = np.concatenate([r.nn_dist_m for r in run_.results if r.nn_dist_m.size] or [np.zeros(0)])
    ax[2].hist(d, bins=60, color="tab:blue")
    ax[2].set_xlabel("NN distance of the final correspondences (m)")
    ax[2].set_ylabel("pairs")
    ax[2].set_title("nearest-neighbour distances")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
