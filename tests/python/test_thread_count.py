"""The ``threads`` option (issue 23): one option for a frame's match (search, deskew, normals) and
the pipeline's reader thread; no pose, count or grid depends on it."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from lidarnn import _core, config, pipeline, sim


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """An RS-16 capture (16 x 1800 cells a frame) of a turning drive."""
    p = tmp_path_factory.mktemp("thread_count") / "drive.pcap"
    sim.simulate(p, frames=8, seed=5, speed_mps=8.0, yaw_rate_dps=15.0)
    return p


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A KITTI folder of 64-beam scans in laser order (the grid fitted from the order)."""
    out = tmp_path_factory.mktemp("thread_count_kitti")
    sim.simulate_sequence(out, format="kitti", beams="hdl64", frames=5, speed_mps=8.0, seed=5)
    return out / "velodyne"


def _same_runs(a: pipeline.Run, b: pipeline.Run) -> None:
    assert len(a.results) == len(b.results) > 3
    np.testing.assert_array_equal(a.poses, b.poses)
    for x, y in zip(a.results, b.results):
        assert (x.ok, x.base, x.iterations, x.correspondences, x.computations) == (
            y.ok,
            y.base,
            y.iterations,
            y.correspondences,
            y.computations,
        )
        np.testing.assert_array_equal(x.nn_dist_m, y.nn_dist_m)


@pytest.mark.parametrize("source", ["drive", "folder"])
def test_poses_do_not_depend_on_the_thread_count(request, source):
    path = request.getfixturevalue(source)
    one = pipeline.run(path, config={"threads": 1})
    assert all(r.ok for r in one.results[1:])
    for threads in (2, 3):
        _same_runs(one, pipeline.run(path, config={"threads": threads}))
    # the reader thread alone, and the match's threads alone, change nothing either
    _same_runs(one, pipeline.run(path, config={"threads": 1}, read_ahead=2))
    _same_runs(one, pipeline.run(path, config={"threads": 2}, read_ahead=0))


def test_one_thread_reads_and_matches_in_turn_and_more_use_a_reader(drive, folder):
    def reader_running(threads):
        seen = []
        pipeline.run(
            drive,
            config={"threads": threads},
            max_frames=3,
            on_frame=lambda _: seen.append(
                any(t.name == "lidarnn-read-ahead" for t in threading.enumerate())
            ),
        )
        return any(seen)

    assert not reader_running(1)
    assert reader_running(2)


def test_threads_is_one_option_of_the_odometry_section(drive, tmp_path):
    (row,) = [o for rows in config.TABLES.values() for o in rows if o.name == "threads"]
    assert row in config.TABLES["odometry"] and row.type == "int"
    assert config.load_text("odometry:\n  threads: 1\n").odometry.threads == 1
    with pytest.raises(_core.Error, match="threads"):
        config.load_text("odometry:\n  threads: two\n")
    for bad in (0, -1):
        with pytest.raises(_core.Error, match="threads"):
            pipeline.run(drive, config={"threads": bad})
    out = tmp_path / "t.tum"
    r = subprocess.run(
        [sys.executable, "-m", "lidarnn", "odometry", str(drive), "-o", str(out)]
        + ["--threads", "1", "--json"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["config"]["threads"] == 1
    bad = subprocess.run(
        [sys.executable, "-m", "lidarnn", "odometry", str(drive), "-o", str(out), "--threads", "0"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode != 0 and "threads" in bad.stderr
