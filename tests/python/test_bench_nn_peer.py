"""bench/nanoflann_peer.cpp, nanoflann as its users call it: its answers against the float64
brute-force oracle on a small simulated workload, its errors on bad input, the note when it is not
built, and its row in BENCHMARK.md. The driver is built by `make test-cpp` (build/cpp) and
installed beside the package: the tests skip without it, and fail under CI=true, where
`make test` builds it first."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from lidarnn import NearestNeighbors
from lidarnn.bench import nn as bench_nn

ROOT = Path(__file__).resolve().parents[2]
QUERY_STRIDE = 10  # every 10th query point: the oracle's brute force stays well under a second


def _driver() -> Path:
    found = bench_nn.find_nanoflann_peer()
    if found is None and os.access(ROOT / "build" / "cpp" / "nanoflann_peer", os.X_OK):
        found = ROOT / "build" / "cpp" / "nanoflann_peer"
    if found is None:
        if os.environ.get("CI") == "true":
            pytest.fail("bench/nanoflann_peer.cpp not built under CI (make test-cpp builds it)")
        pytest.skip("nanoflann_peer not built: cmake --build build/cpp --target nanoflann_peer")
    return found


@pytest.fixture(scope="module")
def workload():
    """The bench's simulated 16 x 900 workload, the bases in world coordinates, the oracle."""
    w = bench_nn.workload_sim(900)
    bases, poses = w["frames"][:5], w["poses"][:5]
    qpose = w["poses"][5]
    q = w["frames"][5].points().astype(np.float64)[::QUERY_STRIDE]
    q = q @ qpose[:3, :3].T + qpose[:3, 3]
    base_pts = np.concatenate(
        [b.points().astype(np.float64) @ T[:3, :3].T + T[:3, 3] for b, T in zip(bases, poses)]
    )
    ref = NearestNeighbors(bases, poses, engine="brute").query(q).sq_dist_m2[:, 0]
    return base_pts, q, ref


def test_driver_answers_within_float32_error_of_the_oracle(workload):
    base_pts, q, ref = workload
    out = bench_nn.run_nanoflann_peer(_driver(), base_pts, q, reps=1)
    assert [r["leaf_size"] for r in out] == list(bench_nn.NANOFLANN_LEAF_SIZES)
    for r in out:
        assert r["points"] == len(base_pts) and r["queries"] == len(q)
        assert r["build_ms"] > 0 and r["query_ms"] > 0 and r["library"].startswith("nanoflann")
        assert r["index"].min() >= 0 and r["index"].max() < len(base_pts)
        d64 = bench_nn._sq_dist_f64(q, base_pts[r["index"]])
        # float32 coordinates (within 100 m: 6e-6 m each) move a distance by a few 1e-5 m at
        # most: the pick is the true nearest point or one that close to it
        assert np.all(np.sqrt(d64) - np.sqrt(ref) <= 1e-4), r["leaf_size"]
        assert np.all(np.abs(np.sqrt(r["sq_dist_m2"]) - np.sqrt(d64)) <= 1e-4), r["leaf_size"]


def test_plain_row_counts_mismatches_with_the_project_rule(workload, monkeypatch):
    base_pts, q, ref = workload
    monkeypatch.setenv("LIDARNN_NANOFLANN_PEER", str(_driver()))
    common = {"workload": "test", "queries": len(q)}
    row = bench_nn.plain_nanoflann_row(common, base_pts, q, ref, np.inf, reps=1)
    assert row["engine"] == bench_nn.NANOFLANN_PLAIN and row["threads"] == 1
    assert row["total_ms"] == row["build_ms"] + row["query_ms"]
    assert set(row["leaf_sizes"]) == {str(x) for x in bench_nn.NANOFLANN_LEAF_SIZES}
    best = row["leaf_sizes"][str(row["leaf_size"])]
    assert best["total_ms"] == min(v["total_ms"] for v in row["leaf_sizes"].values())
    # the tree is built the same way every run, so a second run answers alike: its chosen
    # points' float64 distances, under the rule (1e-9 m^2 + 1e-6 relative), give the same count
    again = bench_nn.run_nanoflann_peer(_driver(), base_pts, q, reps=1)
    r = next(x for x in again if x["leaf_size"] == row["leaf_size"])
    d64 = bench_nn._sq_dist_f64(q, base_pts[r["index"]])
    assert row["mismatches"] == int(np.count_nonzero(np.abs(d64 - ref) > 1e-9 + 1e-6 * ref))
    assert row["mismatches"] <= 0.01 * len(q)


def test_driver_names_the_bad_file(tmp_path):
    driver = _driver()
    (tmp_path / "bad.f32").write_bytes(b"12345")
    np.zeros((4, 3), np.float32).tofile(tmp_path / "q.f32")
    r = subprocess.run(
        [driver, tmp_path / "bad.f32", tmp_path / "q.f32", tmp_path],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1 and "bad.f32: 5 bytes" in r.stderr, r.stderr
    r = subprocess.run(
        [driver, tmp_path / "q.f32", tmp_path / "q.f32", tmp_path, "10,0"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1 and "'0' is not a positive integer" in r.stderr, r.stderr
    with pytest.raises(RuntimeError, match="bases.f32: 0 bytes"):
        bench_nn.run_nanoflann_peer(driver, np.zeros((0, 3)), np.zeros((4, 3)), reps=1)


def test_missing_driver_skips_the_row_with_a_note(monkeypatch, capsys):
    monkeypatch.setenv("LIDARNN_NANOFLANN_PEER", "/nonexistent/nanoflann_peer")
    q = np.zeros((2, 3))
    assert bench_nn.plain_nanoflann_row({}, q, q, np.zeros(2), np.inf, reps=1) is None
    err = capsys.readouterr().err
    assert "nanoflann (C++, as users call it) skipped" in err
    assert "/nonexistent/nanoflann_peer is not an executable file" in err


def _report():
    spec = importlib.util.spec_from_file_location("bench_report", ROOT / "bench" / "report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_report_shows_the_plain_row_when_the_json_has_it(tmp_path):
    report = _report()
    results = tmp_path / "results"
    shutil.copytree(ROOT / "bench" / "results", results)
    path = results / "nn_threads1.json"
    # the run's own plain rows (if it has them) give way to a peer of known speed
    rows = [r for r in json.loads(path.read_text()) if r["engine"] != report.PLAIN]
    plain = []
    for r in rows:
        if r["engine"] == "lidarnn exact" and "iterations" not in r:
            # a peer 4x slower than the exact engine: the 3x goal is met
            p = {**r, "engine": report.PLAIN, "leaf_size": 16, "total_ms": 4 * r["total_ms"]}
            plain.append(p)
    path.write_text(json.dumps(rows + plain))
    text = report.render(results)
    assert "| nanoflann (C++, as users call it) | 1 |" in text
    goal = next(line for line in text.splitlines() if "as its users call it (C++)" in line)
    assert goal.endswith("| 4.00x | yes |"), goal
    assert "(leaf 16) | 4.00x |" in text
