"""What the integer formats cost against the float path and the float engines."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .. import _core
from .design import FULL, params
from .frames import hw_frame, nnt_mm2


def precision_vs_float(
    bases: Sequence,
    base_poses: Sequence,
    query,
    query_pose,
    nnt_m: float = 0.2,
    lookahead: int = 50,
) -> dict:
    """What the integer formats cost, on one query frame:
    * coordinates: the hardware's world points (mm) against float64 (the calibration's formula
      in float64, then the pose in float64) and against the float path the engines use (the
      decoder's float32 xyz, pose in float64): max and RMS per axis, mm;
    * nearest neighbours: the integer exact search (brute force over every base point) against
      the float exact engine, and the integer paper search against the float paper engine:
      queries whose answer (base, cell) differs, and by how much the integer answer is farther
      (float distance to the integer's point minus the float answer's distance, mm)."""
    from ..nn import NearestNeighbors

    prm = params(bases=max(1, len(bases)))
    prm["bases"] = FULL["bases"]
    hq = hw_frame(query, query_pose)
    T = np.asarray(query_pose if query_pose is not None else np.eye(4), dtype=np.float64)
    flt_w = (query.xyz.reshape(-1, 3).astype(np.float64) @ T[:3, :3].T + T[:3, 3]) * 1000.0
    out = _coordinate_errors(query, hq, T, flt_w)
    # nearest neighbours
    stores = [hw_frame(f, P).base() for f, P in zip(bases, base_poses)]
    qid, pos, xyz = hq.queries()
    base_world = [
        (f.xyz.reshape(-1, 3).astype(np.float64) @ np.asarray(P)[:3, :3].T + np.asarray(P)[:3, 3])
        for f, P in zip(bases, base_poses)
    ]
    qf = flt_w[qid] / 1000.0
    for name, method, cfg in (
        ("exact", "exact", {"nnt_enable": False, "lookahead": 50}),
        (
            "paper",
            "paper",
            {"nnt_enable": nnt_m > 0, "nnt_mm2": nnt_mm2(nnt_m), "lookahead": lookahead},
        ),
    ):
        integer = _core.hw_array_reference(prm, stores, cfg, qid, pos, xyz)
        eng = NearestNeighbors(
            bases,
            base_poses,
            engine=method,
            nnt_m=nnt_m if method == "paper" else None,
            lookahead=lookahead,
        )
        fl = eng.query_frame(query, T)
        out[f"nn_{name}"] = _answer_differences(integer, fl, qid, base_world, qf)
    return out


def _coordinate_errors(query, hq, T: np.ndarray, flt_w: np.ndarray) -> dict:
    """The hardware's world points (mm) against the float64 conversion and the float path."""
    sensor_mm, world_mm = hq.points()
    v = np.asarray(query.valid, dtype=bool).reshape(-1)
    # float64 reference of the conversion
    rings, cols = query.valid.shape
    chan = np.repeat(np.asarray(query.channel_of_ring, dtype=np.uint8), cols)
    ref_s = _core.convert_reference(
        np.ascontiguousarray(query.raw_distance.reshape(-1), dtype=np.uint16),
        np.ascontiguousarray(chan),
        np.ascontiguousarray(np.where(v, query.azimuth_cdeg.reshape(-1), 0), dtype=np.uint16),
        dict(query.calibration),
    )
    ref_w = (np.asarray(ref_s, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]) * 1000.0
    e_ref = world_mm[v] - ref_w[v]
    e_flt = world_mm[v] - flt_w[v]
    return {
        "points": int(v.sum()),
        "coord_err_vs_float64_mm": {
            "max": float(np.abs(e_ref).max()),
            "rms": float(np.sqrt((e_ref**2).mean())),
        },
        "coord_err_vs_float_path_mm": {
            "max": float(np.abs(e_flt).max()),
            "rms": float(np.sqrt((e_flt**2).mean())),
        },
    }


def _answer_differences(integer: dict, fl, qid, base_world: list, qf: np.ndarray) -> dict:
    """Queries whose integer answer (base, cell) differs from the float engine's, and by how much
    the integer answer is farther (float distances, mm)."""
    fb, fi = fl.base[qid, 0], fl.index[qid, 0]
    ib, ic = integer["base"].astype(np.int64), integer["cell"].astype(np.int64)
    differ = (fb != ib) | (fi != ic)
    # float distance of the integer's answer
    p_int = np.stack([base_world[b][c] for b, c in zip(ib, ic)]) if len(ib) else np.zeros((0, 3))
    d_int = np.sqrt(((p_int - qf) ** 2).sum(1))
    d_flt = np.sqrt(fl.sq_dist_m2[qid, 0])
    excess = (d_int - d_flt) * 1000.0
    return {
        "queries": int(len(qid)),
        "differ": int(differ.sum()),
        "differ_fraction": float(differ.mean()) if len(qid) else 0.0,
        "excess_mm_max": float(excess[differ].max()) if differ.any() else 0.0,
        "excess_mm_mean_of_differing": float(excess[differ].mean()) if differ.any() else 0.0,
        "excess_mm_max_abs": float(np.abs(excess).max()) if len(qid) else 0.0,
    }
