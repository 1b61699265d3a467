"""The figure of an odometry run: the trajectory from above (with ground truth), the time per
stage, and the distances of the final correspondences (matplotlib, imported when drawing)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from .evaluation import associate_poses
from .odometry import STAGES

if TYPE_CHECKING:
    from .pipeline import Run


def plot(
    path: str | os.PathLike,
    run_: Run,
    gt: Optional[tuple[np.ndarray, np.ndarray]] = None,
    title: str = "",
) -> Path:
    """Top view of the trajectory (with ground truth), per-stage time, NN-distance histogram;
    the file written (a path without a suffix gets .png, as matplotlib saves it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(16, 5))
    P = run_.poses
    if gt is not None:  # (stamps_ns or None, poses), as evaluation.load_ground_truth gives it
        ei, gi, _ = associate_poses(run_.stamps_ns, len(P), gt[0], len(gt[1]))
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
    ax[1].barh(
        stages,
        [table[s]["p99"] - table[s]["median"] for s in stages],
        left=[table[s]["median"] for s in stages],
        color="tab:gray",
        alpha=0.5,
        label="to p99",
    )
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
    out = Path(path)
    if not out.suffix:
        out = out.with_name(out.name + ".png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
