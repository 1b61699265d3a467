"""A trajectory against ground truth: the poses paired (by stamps when both sides have them,
nearest within 20 ms, else by index when the counts match), ``evaluate``'s metrics (evo's APE and
RPE, the KITTI devkit's segment errors: ``lidarnn.metrics``), what ``lidarnn odometry`` prints of
them, and a results folder like KISS-ICP's. The files (TUM, KITTI poses and calib.txt) are read
and written by ``lidarnn.trajectory``; its names and the metrics' import from here as well.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Optional

import numpy as np

from .metrics import (  # noqa: F401
    KITTI_LENGTHS_M,
    KITTI_STEP_FRAMES,
    _stats,
    ape_translation,
    kitti_metrics,
    path_lengths_m,
    rpe,
    segment_errors,
    umeyama_rigid,
)
from .trajectory import (  # noqa: F401
    _stamp_s,
    kitti_camera_to_lidar,
    load_ground_truth,
    read_kitti_calib,
    read_kitti_poses,
    read_trajectory,
    read_tum,
    write_trajectory,
)

#: Nearest ground-truth stamp accepted for an estimated pose (the simulator's poses are at the
#: 0 deg crossing, a frame's stamp is its first firing: at most one firing, 55.5 us, apart).
MAX_STAMP_DIFF_NS = 20_000_000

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


# ---- evaluation -------------------------------------------------------------------------------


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
