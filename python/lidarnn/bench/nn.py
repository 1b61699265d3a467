"""``lidarnn bench nn``: the paper's workload against the field, peers in the same run.

A query frame (16 x 900 = 14,400 or 16 x 1800 = 28,800 cells) moved by a pose, against 5 base
frames with their poses. Sources: the simulator (a moving sequence: every frame differs) and real
captures moved by known rigid motions (real captures here are nearly static, which flatters a
scan-order search; the moved ones do not). Every engine answers the same queries; mismatches are
counted against lidarnn's float64 brute force (the oracle) with the DEVELOPERS.md rule.

Two nanoflann rows: ``lidarnn kdtree`` is nanoflann inside lidarnn's wrapper (its frames, poses and
Python API), and the plain-nanoflann row is bench/nanoflann_peer.cpp, nanoflann as its users call
it from C++ (one float32 cloud of the bases' world points, ``knnSearch`` per query, one thread).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median
from typing import Callable, Optional

import numpy as np

import lidarnn
from ..nn import ENGINES, NearestNeighbors

KDTREE_WRAPPER = "lidarnn kdtree (wrapper over nanoflann)"
NANOFLANN_PLAIN = "nanoflann (C++, as users call it)"
NANOFLANN_LEAF_SIZES = (10, 16, 20, 32)  # the row reports the fastest; the JSON has each


def _pose(t, yaw_deg, pitch_deg=0.0):
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry
    T[:3, 3] = t
    return T


def workload_sim(columns: int, seed: int = 5, speed_mps: float = 10.0, yaw_dps: float = 20.0):
    """6 consecutive simulated frames (5 bases + the query frame) with their true poses."""
    from ..sim import simulate_truth

    rpm = 600 if columns == 1800 else 1200
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "w.pcap")
        truth = simulate_truth(
            path, frames=7, rpm=rpm, seed=seed, speed_mps=speed_mps, yaw_rate_dps=yaw_dps
        )
        frames = [f for f in lidarnn.open(path) if f.num_valid > 0.8 * f.valid.size * 0.5][:6]
    poses = list(truth["T_world_sensor"][: len(frames)])
    return {
        "name": f"simulated drive 16 x {columns}, {speed_mps:g} m/s, {yaw_dps:g} deg/s",
        "frames": frames,
        "poses": poses,
        "moving": True,
    }


def workload_moved(frames, name, shift_m=1.0, yaw_deg=5.0):
    """Real frames: bases at identity; the query frame moved by a known motion."""
    return {
        "name": f"{name}, query moved {shift_m:g} m / {yaw_deg:g} deg",
        "frames": frames,
        "poses": [np.eye(4)] * (len(frames) - 1) + [_pose([shift_m, 0.3 * shift_m, 0.0], yaw_deg)],
        "moving": False,
    }


def _timeit(fn: Callable, reps: int):
    ts, out = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return ts, out


def _mismatches(sq, ref):
    ok = np.isfinite(ref)
    bad = ~ok & np.isfinite(sq)
    with np.errstate(invalid="ignore"):  # inf - inf where neither found one: not compared
        bad |= ok & ~(np.abs(sq - ref) <= 1e-9 + 1e-6 * np.where(ok, ref, 0))
    return int(np.count_nonzero(bad))


def find_nanoflann_peer() -> Optional[Path]:
    """The plain-nanoflann driver: $LIDARNN_NANOFLANN_PEER, beside the installed package, or in
    the source tree's build folders (``make test-cpp`` builds build/cpp/nanoflann_peer)."""
    env = os.environ.get("LIDARNN_NANOFLANN_PEER")
    if env:
        return Path(env) if os.access(env, os.X_OK) else None
    pkg = Path(lidarnn.__file__).resolve().parent
    for p in (
        pkg / "nanoflann_peer",
        pkg.parents[1] / "build" / "cpp" / "nanoflann_peer",
        pkg.parents[1] / "build" / "dev" / "nanoflann_peer",
    ):
        if os.access(p, os.X_OK):
            return p
    return None


def run_nanoflann_peer(
    driver, base_pts, q, reps: int = 5, leaf_sizes=NANOFLANN_LEAF_SIZES
) -> list[dict]:
    """Runs the driver over float32 copies of the cloud and the queries, as a user's float cloud
    holds them. Per leaf size: the driver's medians and minima (ms), and its answers (``index``
    into the cloud, ``sq_dist_m2`` as nanoflann computed it in float32)."""
    with tempfile.TemporaryDirectory() as tmp:
        np.ascontiguousarray(base_pts, dtype="<f4").tofile(os.path.join(tmp, "bases.f32"))
        np.ascontiguousarray(q, dtype="<f4").tofile(os.path.join(tmp, "queries.f32"))
        cmd = [str(driver), "bases.f32", "queries.f32", "."]
        cmd += [",".join(str(x) for x in leaf_sizes), str(reps)]
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"{driver} failed ({proc.returncode}): {proc.stderr.strip()}")
        out = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
        n = len(q)
        for r in out:
            raw = np.fromfile(os.path.join(tmp, f"answers_leaf{r['leaf_size']}.bin"), np.uint8)
            if raw.size != 8 * n:
                raise RuntimeError(f"{driver}: {raw.size} bytes of answers for {n} queries")
            r["index"] = raw[: 4 * n].view("<u4").astype(np.int64)
            r["sq_dist_m2"] = raw[4 * n :].view("<f4").astype(np.float64)
    return out


def _sq_dist_f64(q, points):
    """Squared distances in float64 with the oracle's operations (dx*dx + dy*dy + dz*dz)."""
    d = q - points
    return d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]


def plain_nanoflann_row(
    common: dict, base_pts, q, ref, cut: float, reps: int, iterations: Optional[int] = None
) -> Optional[dict]:
    """The plain-nanoflann row (the fastest leaf size; each one under ``leaf_sizes``), or None
    with a note when the driver is not built. The float32 tree answers within float32 error:
    its chosen points' distances, recomputed in float64, are counted against the oracle with
    the same rule as every engine, and the mismatches are reported as they are. ``iterations``:
    ``q`` is that many ICP iterations' queries in turn, answered after one build (as a user's
    loop does); ``query_ms`` is then per iteration and ``total_ms`` the whole series."""
    driver = find_nanoflann_peer()
    if driver is None:
        if iterations is not None:
            return None  # the single queries' row has said why
        env = os.environ.get("LIDARNN_NANOFLANN_PEER")
        why = (
            f"LIDARNN_NANOFLANN_PEER={env} is not an executable file"
            if env
            else "bench/nanoflann_peer.cpp not built: make build/cpp/build.ninja && "
            "cmake --build build/cpp --target nanoflann_peer, or set LIDARNN_NANOFLANN_PEER"
        )
        print(f"bench nn: {NANOFLANN_PLAIN} skipped ({why})", file=sys.stderr)
        return None
    per_leaf = {}
    for r in run_nanoflann_peer(driver, base_pts, q, reps):
        d = _sq_dist_f64(q, base_pts[r["index"]])
        per_leaf[r["leaf_size"]] = {
            **{k: r[k] for k in ("build_ms", "build_ms_min", "query_ms", "query_ms_min")},
            "total_ms": r["build_ms"] + r["query_ms"],
            "mismatches": _mismatches(np.where(d <= cut, d, np.inf), ref),
            "library": r["library"],
        }
    leaf = min(per_leaf, key=lambda k: per_leaf[k]["total_ms"])
    best = per_leaf[leaf]
    per_it = 1 if iterations is None else iterations
    return {
        **common,
        "engine": NANOFLANN_PLAIN,
        "library": f"{best['library']} (float32 cloud, leaf {leaf})",
        "threads": 1,
        **({} if iterations is None else {"iterations": iterations}),
        **{k: best[k] for k in ("build_ms", "build_ms_min")},
        **{k: best[k] / per_it for k in ("query_ms", "query_ms_min")},
        "total_ms": best["total_ms"],
        "mismatches": best["mismatches"],
        "leaf_size": leaf,
        "leaf_sizes": {str(k): {x: v[x] for x in v if x != "library"} for k, v in per_leaf.items()},
        "repetitions": reps,
    }


def add_plain_nanoflann_ratios(rows: list[dict]) -> None:
    """``vs_plain_nanoflann`` on each one-thread row: plain nanoflann's build + query over the
    row's (above 1: faster than nanoflann as its users call it)."""
    plain = next((r for r in rows if r["engine"] == NANOFLANN_PLAIN), None)
    if plain is None:
        return
    for r in rows:
        if r["threads"] == 1 and r["workload"] == plain["workload"]:
            r["vs_plain_nanoflann"] = plain["total_ms"] / r["total_ms"]


def _peers():
    """(engine, library, build(points)->obj, query(obj, q)->sq_dist) for each peer installed."""
    out = []
    try:
        import scipy
        from scipy.spatial import cKDTree

        out.append(
            (
                "scipy cKDTree",
                f"scipy {scipy.__version__}",
                lambda p, th: cKDTree(p),
                lambda t, q, th: t.query(q, k=1, workers=th)[0] ** 2,
            )
        )
    except ImportError:
        pass
    try:
        import pykdtree
        from pykdtree.kdtree import KDTree as PyKD
        from threadpoolctl import threadpool_limits

        def pq(t, q, th):
            # pykdtree queries on every OpenMP thread and has no threads argument: without the
            # limit, its "1 thread" rows ran on both cores
            with threadpool_limits(limits=th, user_api="openmp"):
                return t.query(q, k=1)[0] ** 2

        out.append(
            (
                "pykdtree",
                f"pykdtree {getattr(pykdtree, '__version__', '')}".strip(),
                lambda p, th: PyKD(p),
                pq,
            )
        )
    except ImportError:
        pass
    try:
        import small_gicp

        out.append(
            (
                "small_gicp KdTree",
                "small_gicp",
                lambda p, th: small_gicp.KdTree(p, num_threads=th),
                lambda t, q, th: np.asarray(t.batch_nearest_neighbor_search(q, num_threads=th)[1]),
            )
        )
    except ImportError:
        pass
    try:
        import faiss

        def fb(p, th):
            faiss.omp_set_num_threads(th)
            ix = faiss.IndexFlatL2(3)
            ix.add(p.astype(np.float32))
            return ix

        out.append(
            (
                "FAISS IndexFlatL2",
                f"faiss {faiss.__version__}",
                fb,
                lambda ix, q, th: ix.search(q.astype(np.float32), 1)[0][:, 0].astype(np.float64),
            )
        )
    except ImportError:
        pass
    try:
        import open3d as o3d

        def ob(p, th):
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
            return o3d.geometry.KDTreeFlann(pc)

        def oq(t, q, th):
            return np.array([t.search_knn_vector_3d(x, 1)[2][0] for x in q])

        out.append(("Open3D KDTreeFlann", f"open3d {o3d.__version__}", ob, oq))
    except (ImportError, OSError) as e:  # e.g. a missing system library: say so, go on
        import sys

        print(f"bench nn: Open3D skipped ({e})", file=sys.stderr)
    return out


def _times(builds: list, queries: list) -> dict:
    """A row's timing fields from its repetitions' build and query times (ms)."""
    return {
        "build_ms": median(builds),
        "build_ms_min": min(builds),
        "query_ms": median(queries),
        "query_ms_min": min(queries),
        "total_ms": median(builds) + median(queries),
    }


def run_workload(
    w: dict,
    reps: int = 5,
    threads=(1, 2),
    engines=ENGINES,
    peers: bool = True,
    nnt: float = 0.2,
    lookahead: int = 50,
    max_distance: Optional[float] = None,
) -> tuple[list[dict], dict]:
    frames, poses = w["frames"], w["poses"]
    bases, bposes, qf, qpose = frames[:5], poses[:5], frames[5], poses[5]
    pts = qf.points().astype(np.float64)
    q = pts @ qpose[:3, :3].T + qpose[:3, 3]
    base_pts = np.concatenate(
        [b.points().astype(np.float64) @ T[:3, :3].T + T[:3, 3] for b, T in zip(bases, bposes)]
    )
    common = {
        "workload": w["name"],
        "frame_points": int(qf.valid.size),
        "queries": len(q),
        "bases": len(bases),
        "base_points": len(base_pts),
        "max_distance_m": max_distance,
    }
    # the oracle under the same cut-off; peers have none, so theirs is applied to their answers
    oracle = NearestNeighbors(
        bases, bposes, engine="brute", threads=max(threads), max_distance_m=max_distance
    )
    ref = oracle.query(q).sq_dist_m2[:, 0]
    cut = np.inf if max_distance is None else max_distance**2
    rows, stats = [], {}
    for method in engines:
        for th in threads:
            if method == "brute" and th != max(threads) and reps > 1:
                r_reps = 1  # minutes per repetition on 2 cores: one is enough
            else:
                r_reps = reps
            kw = dict(engine=method, max_distance_m=max_distance, threads=th)
            if method == "paper":
                kw.update(nnt_m=nnt, lookahead=lookahead)
            builds, nn = _timeit(lambda: NearestNeighbors(bases, bposes, **kw), r_reps)
            queries, res = _timeit(lambda: nn.query(q), r_reps)
            rows.append(
                {
                    **common,
                    "engine": KDTREE_WRAPPER if method == "kdtree" else f"lidarnn {method}",
                    "library": "lidarnn" if method != "kdtree" else "lidarnn over nanoflann 1.4",
                    "threads": th,
                    **_times(builds, queries),
                    "mismatches": _mismatches(res.sq_dist_m2[:, 0], ref),
                    "computations_mean": float(res.computations.mean()),
                    "computations_p99": float(np.percentile(res.computations, 99)),
                    "computations_max": int(res.computations.max()),
                    "repetitions": r_reps,
                }
            )
            if method == "brute":
                rows[-1]["pairs_per_s"] = len(q) * len(base_pts) / (median(queries) * 1e-3)
            stats[method] = res.computations
    if peers and 1 in threads:
        plain = plain_nanoflann_row(common, base_pts, q, ref, cut, reps)
        if plain is not None:  # beside the wrapper's rows
            at = max(i for i, r in enumerate(rows) if r["engine"] == KDTREE_WRAPPER) + 1
            rows.insert(at, plain)
    if peers:
        for name, lib, build, query in _peers():
            for th in threads:
                if name.startswith("Open3D") and th > 1:
                    continue  # its Python query is per point and single-threaded
                builds, obj = _timeit(lambda: build(base_pts, th), reps)
                queries, sq = _timeit(lambda: query(obj, q, th), reps)
                rows.append(
                    {
                        **common,
                        "engine": name,
                        "library": lib,
                        "threads": th,
                        **_times(builds, queries),
                        "mismatches": _mismatches(
                            np.where(np.asarray(sq, dtype=np.float64) <= cut, sq, np.inf), ref
                        ),
                        "repetitions": reps,
                    }
                )
    add_plain_nanoflann_ratios(rows)
    return rows, stats


def icp_measured(
    w: dict, iterations: int = 10, max_distance: float = 1.0, reps: int = 3, peers: bool = True
) -> list[dict]:
    """ICP-like iterations, measured: the query frame starts 0.3 m / 3 deg off its pose and the
    error halves every iteration (as a converging ICP's would); the same bases throughout. Per
    engine: build once, then one query per iteration; ``lidarnn exact (hinted)`` passes each
    iteration's result as the next one's hint. Medians over ``reps`` runs of the whole series."""
    frames, poses = w["frames"], w["poses"]
    bases, bposes, qf, qpose = frames[:5], poses[:5], frames[5], poses[5]
    pts = qf.points().astype(np.float64)
    series = []
    for i in range(iterations):
        f = 0.5**i
        T = qpose @ _pose([0.3 * f, -0.15 * f, 0.05 * f], 3.0 * f)
        series.append(pts @ T[:3, :3].T + T[:3, 3])
    oracle = NearestNeighbors(bases, bposes, engine="brute", max_distance_m=max_distance)
    refs = [oracle.query(q).sq_dist_m2[:, 0] for q in series]
    base_pts = np.concatenate(
        [b.points().astype(np.float64) @ T[:3, :3].T + T[:3, 3] for b, T in zip(bases, bposes)]
    )
    cut = max_distance**2

    def run_lidarnn(method, hinted):  # build timed from Python, as the peers' are
        t0 = time.perf_counter()
        nn = NearestNeighbors(bases, bposes, engine=method, max_distance_m=max_distance)
        build, qms, bad, prev = (time.perf_counter() - t0) * 1e3, [], 0, None
        for q, ref in zip(series, refs):
            t0 = time.perf_counter()
            r = nn.query(q, hint=prev if hinted else None)
            qms.append((time.perf_counter() - t0) * 1e3)
            bad += _mismatches(r.sq_dist_m2[:, 0], ref)
            prev = r
        return build, qms, bad

    engines = [
        ("lidarnn exact", "lidarnn", lambda: run_lidarnn("exact", False)),
        ("lidarnn exact (hinted)", "lidarnn", lambda: run_lidarnn("exact", True)),
        (KDTREE_WRAPPER, "lidarnn over nanoflann 1.4", lambda: run_lidarnn("kdtree", False)),
    ]
    try:
        import scipy
        from scipy.spatial import cKDTree
    except ImportError:
        scipy = None

    def run_scipy():
        t0 = time.perf_counter()
        tree = cKDTree(base_pts)
        build, qms, bad = (time.perf_counter() - t0) * 1e3, [], 0
        for q, ref in zip(series, refs):
            t0 = time.perf_counter()
            d = tree.query(q, k=1, distance_upper_bound=max_distance)[0] ** 2
            qms.append((time.perf_counter() - t0) * 1e3)
            bad += _mismatches(np.where(d <= cut, d, np.inf), ref)
        return build, qms, bad

    if peers and scipy is not None:
        engines.append(("scipy cKDTree", f"scipy {scipy.__version__}", run_scipy))
    out = []
    for name, lib, fn in engines:
        runs = [fn() for _ in range(reps)]
        build = median(r[0] for r in runs)
        query = median(sum(r[1]) for r in runs)
        out.append(
            {
                "workload": w["name"],
                "engine": name,
                "library": lib,
                "threads": 1,
                "frame_points": int(qf.valid.size),
                "bases": len(bases),
                "iterations": iterations,
                "max_distance_m": max_distance,
                "build_ms": build,
                "query_ms": query / iterations,
                "total_ms": build + query,
                "mismatches": max(r[2] for r in runs),
                "repetitions": reps,
            }
        )
    if peers:
        common = {k: out[0][k] for k in ("workload", "frame_points", "bases", "max_distance_m")}
        plain = plain_nanoflann_row(
            common, base_pts, np.concatenate(series), np.concatenate(refs), cut, reps, iterations
        )
        if plain is not None:  # beside the wrapper's row
            at = next(i for i, r in enumerate(out) if r["engine"] == KDTREE_WRAPPER) + 1
            out.insert(at, plain)
            add_plain_nanoflann_ratios(out)
    return out


def icp_iterations(rows: list[dict], iterations=(1, 2, 5, 10, 20)) -> list[dict]:
    """The paper's Table II: build once + i queries over the same bases, from measured medians
    (the single-query rows; icp_measured rows carry their own iterations)."""
    out = []
    for r in rows:
        if r["threads"] != 1 or "iterations" in r:
            continue
        for i in iterations:
            out.append(
                {
                    "workload": r["workload"],
                    "engine": r["engine"],
                    "iterations": i,
                    "total_ms": r["build_ms"] + i * r["query_ms"],
                }
            )
    return out


def plot_histogram(stats: dict, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for method, c in stats.items():
        ax.hist(np.maximum(c, 1), bins=np.logspace(0, 6, 61), histtype="step", label=method)
    ax.set_xscale("log")
    ax.set_xlabel("distance computations per query")
    ax.set_ylabel("queries")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def real_workloads() -> list[dict]:
    """Real captures (nearly static), the query frame moved by known motions."""
    from pathlib import Path

    data = Path(
        os.environ.get(
            "LIDARNN_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"
        )
    )
    out = []
    for name, rel in [
        ("VLP-16 VeloView (real)", "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap"),
        ("Helios-5515 (real)", "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap"),
    ]:
        p = data / rel
        if not p.exists():
            continue
        frames = [f for f in lidarnn.open(p)]
        full = [f for f in frames if f.num_valid > 0.5 * max(g.num_valid for g in frames)]
        if len(full) < 6:
            full = (full * 6)[:6]  # fewer full revolutions than 6: reuse them (stated in the name)
            name += " (bases repeated)"
        for shift, yaw in [(0.5, 1.0), (2.0, 10.0)]:
            out.append(workload_moved(full[:6], name, shift, yaw))
    return out


def print_table(rows: list[dict], icp: list[dict]) -> None:
    from .._console import console
    from rich.table import Table

    con = console()
    measured = [r for r in rows if "iterations" in r]
    rows = [r for r in rows if "iterations" not in r]
    for w in dict.fromkeys(r["workload"] for r in rows):
        sub = [r for r in rows if r["workload"] == w]
        t = Table(
            title=f"{w}: {sub[0]['queries']} queries, {sub[0]['bases']} bases, "
            f"{sub[0]['base_points']} base points (medians, ms)"
        )
        for c in [
            "engine",
            "threads",
            "build",
            "query",
            "total",
            "mismatches",
            "comp. mean/p99/max",
            "plain nanoflann / this",
        ]:
            t.add_column(c)
        for r in sub:
            comp = (
                f"{r['computations_mean']:.0f}/{r['computations_p99']:.0f}/{r['computations_max']}"
                if "computations_mean" in r
                else ""
            )
            t.add_row(
                r["engine"],
                str(r["threads"]),
                f"{r['build_ms']:.2f}",
                f"{r['query_ms']:.2f}",
                f"{r['total_ms']:.2f}",
                str(r["mismatches"]),
                comp,
                f"{r['vs_plain_nanoflann']:.2f}x" if "vs_plain_nanoflann" in r else "",
            )
        con.print(t)
    t = Table(title="ICP iterations over the same bases (build once + i queries, 1 thread, ms)")
    its = sorted({x["iterations"] for x in icp})
    t.add_column("workload / engine")
    for i in its:
        t.add_column(str(i))
    keys = list(dict.fromkeys((x["workload"], x["engine"]) for x in icp))
    for wk, e in keys:
        vals = {
            x["iterations"]: x["total_ms"] for x in icp if x["workload"] == wk and x["engine"] == e
        }
        t.add_row(f"{wk[:28]} / {e}", *[f"{vals[i]:.1f}" for i in its])
    con.print(t)
    if measured:
        t = Table(
            title="ICP iterations, measured: the query frame's error halves each iteration "
            "(1 thread, 1 m cut-off, ms)"
        )
        for c in [
            "workload",
            "engine",
            "iterations",
            "build",
            "query / it.",
            "total",
            "mismatches",
            "x vs kdtree",
            "plain nanoflann / this",
        ]:
            t.add_column(c)
        for r in measured:
            kd = next(
                (
                    x["total_ms"]
                    for x in measured
                    if x["workload"] == r["workload"] and x["engine"] == KDTREE_WRAPPER
                ),
                None,
            )
            t.add_row(
                r["workload"][:28],
                r["engine"],
                str(r["iterations"]),
                f"{r['build_ms']:.2f}",
                f"{r['query_ms']:.2f}",
                f"{r['total_ms']:.2f}",
                str(r["mismatches"]),
                f"{kd / r['total_ms']:.2f}" if kd else "",
                f"{r['vs_plain_nanoflann']:.2f}x" if "vs_plain_nanoflann" in r else "",
            )
        con.print(t)


def brute_peak() -> dict:
    """The ceiling for brute force: its inner loop on L1-resident data, one thread (pairs/s)."""
    from .. import _core

    rates = _core.brute_peak_pairs_per_s(9)
    return {"pairs_per_s_median": median(rates), "pairs_per_s_max": max(rates)}
