"""Issue 20, items 3 (the README loop on a capture's partial first sweep) and 5: values of the wrong
type or out of range are one clear lidarnn.Error naming the option (not std::bad_cast, nanobind's
TypeError or a silent no-op), far queries follow one rule in every engine, long queries see Ctrl-C,
and a pipe reads like a file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

import lidarnn
from conftest import real_file
from lidarnn.sim import simulate


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    p = tmp_path_factory.mktemp("errors") / "drive.pcap"
    simulate(p, frames=3, seed=31, speed_mps=4.0)
    return p


@pytest.fixture(scope="module")
def frames(capture):
    return list(lidarnn.open(capture))


def run_cli(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "lidarnn", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        **kw,
    )


@pytest.mark.parametrize(
    "options,match",
    [
        ({"split_deg": "abc"}, "'split_deg' must be a number"),
        ({"split_deg": float("nan")}, "'split_deg' must be a finite number"),
        (
            {"calibration_wait_packets": -1},
            "'calibration_wait_packets' must be a non-negative integer",
        ),
        ({"raw_payload_bytes": -1}, "'raw_payload_bytes' must be a non-negative integer"),
        ({"raw_payload_bytes": 10**12}, "'raw_payload_bytes' must be a UDP payload size"),
        ({"distance_resolution_m": -1.0}, "distance_resolution_m"),
        ({"distance_resolution_m": float("nan")}, "distance_resolution_m"),
        ({"min_range_m": 10.0, "max_range_m": 5.0}, "keeps no point"),
        ({"data_port": 70000}, "'data_port' must be a UDP port"),
        ({"data_port": 2**40}, "'data_port' must be an integer"),
        ({"resolution_from_difop": "yes"}, "True or False"),
        ({"sensor_address": "10.0.0.1"}, "applies to live sources"),
        ({"timeout_s": 2.0}, "applies to live sources"),
    ],
)
def test_reader_options_are_checked(capture, options, match):
    with pytest.raises(lidarnn.Error, match=match):
        lidarnn.open(capture, **options)


def test_live_only_options_on_a_bag_are_an_error():
    bag = real_file("velodyne-vlp16-dual-nebula")
    with pytest.raises(lidarnn.Error, match="applies to live sources"):
        lidarnn.open(bag, sensor_address="10.0.0.1")


@pytest.mark.parametrize(
    "config,match",
    [
        ({"cache_bytes": -1}, "'cache_bytes' must be a non-negative integer"),
        ({"cache_bytes": 1.5}, "'cache_bytes' must be a non-negative integer"),
        ({"cache_bytes": 2**64}, "'cache_bytes' must be a non-negative integer"),
        ({"deskew": "yes"}, "'deskew' must be True or False"),
        ({"max_bases": 0}, "max_bases"),
        ({"max_bases": 10**6}, "max_bases must be in 1..64"),
        ({"threads": 0}, "threads"),
        ({"voxel_m": float("nan")}, "voxel_m"),
        ({"min_range_m": 10.0, "max_range_m": 5.0}, "must be below max_range_m"),
        ({"max_correspondence_m": float("inf")}, "max_correspondence_m"),
        ({"base_min_inlier_fraction": 2.0}, "base_min_inlier_fraction"),
        ({"engine": 3}, "'engine' must be a string"),
        ({"T_world_first": np.eye(3)}, "T_world_first must be a 4 x 4"),
    ],
)
def test_odometry_options_are_checked(config, match):
    with pytest.raises(lidarnn.Error, match=match):
        lidarnn.Odometry(**config)


def test_frames_of_the_wrong_shape_are_clear_errors(frames):
    f = frames[1]
    flat = lidarnn.Frame(xyz=f.xyz, valid=f.valid, intensity=f.intensity, stamp_ns=f.stamp_ns)
    flat.xyz = f.xyz.reshape(-1, 3)  # replaced after construction
    with pytest.raises(lidarnn.Error, match=r"xyz has shape \(\d+, 3\)"):
        lidarnn.Odometry().register(flat)
    with pytest.raises(lidarnn.Error, match="xyz has shape"):
        lidarnn.NearestNeighbors([flat])
    with pytest.raises(lidarnn.Error, match="valid must be"):
        lidarnn.Frame(
            xyz=f.xyz.reshape(-1, 3),
            valid=f.valid.ravel(),
            intensity=f.intensity,
            stamp_ns=f.stamp_ns,
        )
    nn = lidarnn.NearestNeighbors([f])
    with pytest.raises(lidarnn.Error, match="4 x 4"):
        nn.query_frame(f, np.eye(3))
    with pytest.raises(lidarnn.Error, match="T_guess"):
        lidarnn.Odometry().register(f, np.eye(3))


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"columns": 2**31}, "columns must be in"),
        ({"rings": 2**40}, "rings must be in"),
        ({"columns": "x"}, "columns must be an integer"),
        ({"split_deg": "0"}, "split_deg must be a number"),
    ],
)
def test_organize_arguments_are_checked(kw, match):
    pts = np.random.default_rng(1).uniform(-10, 10, (1000, 3))
    with pytest.raises(lidarnn.Error, match=match):
        lidarnn.organize(pts, **kw)


@pytest.mark.parametrize(
    "kw",
    [
        {"threads": 0},
        {"lookahead": -1},
        {"threads": "2"},
        {"max_distance_m": "1"},
        {"nnt_m": float("nan")},
    ],
)
def test_engine_settings_are_checked(frames, kw):
    with pytest.raises(lidarnn.Error):
        lidarnn.NearestNeighbors(frames[:1], **kw)


@pytest.mark.parametrize("method", ["exact", "paper", "kdtree", "brute"])
def test_far_queries_find_nothing_in_every_engine(frames, method):
    """A neighbour 1e300 m away has an infinite squared distance: no neighbour, in every engine
    (exact, paper and brute answered found=1 with sq_dist=inf, the k-d tree 'not found')."""
    nn = lidarnn.NearestNeighbors(frames[:1], engine=method, nnt_m=0.2)
    q = np.array([[1e300, 0, 0], [0, -1e300, 5], [1.0, 2.0, 0.0]])
    r = nn.query(q, k=2)
    assert not r.found[:2].any()
    assert (
        np.all(r.base[:2] == -1)
        and np.all(r.index[:2] == -1)
        and np.all(np.isinf(r.sq_dist_m2[:2]))
    )
    assert r.found[2].all() and np.isfinite(r.sq_dist_m2[2]).all()


def test_a_long_query_sees_ctrl_c(tmp_path):
    """SIGINT in the middle of a brute-force query over many points ends it with
    KeyboardInterrupt within seconds (it was ignored for the whole call: 72 s)."""
    script = tmp_path / "long.py"
    script.write_text(
        textwrap.dedent("""
        import signal, time, sys, numpy as np, lidarnn
        # a shell's background job starts with SIGINT ignored, and Python keeps that: what a
        # user's Ctrl-C does is the default handler
        signal.signal(signal.SIGINT, signal.default_int_handler)
        rng = np.random.default_rng(3)
        xyz = rng.uniform(-50, 50, (64, 4000, 3)).astype(np.float32)
        f = lidarnn.Frame(xyz=xyz, valid=np.ones((64, 4000), bool),
                          intensity=np.zeros((64, 4000), np.uint8),
                          stamp_ns=np.zeros((64, 4000), np.int64))
        nn = lidarnn.NearestNeighbors([f], engine="brute")
        q = rng.uniform(-50, 50, (2_000_000, 3))
        print("ready", flush=True)
        t0 = time.monotonic()
        try:
            nn.query(q)
            print("finished", time.monotonic() - t0, flush=True)
        except KeyboardInterrupt:
            print("interrupted", time.monotonic() - t0, flush=True)
    """)
    )
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    threading.Timer(1.0, lambda: p.send_signal(signal.SIGINT)).start()
    out = p.communicate(timeout=60)[0].split()
    assert out[0] == "interrupted", out
    assert float(out[1]) < 15


def test_a_pipe_reads_like_the_file(capture, tmp_path):
    """Sniffing the format used to consume a pipe's first bytes ("unknown file format")."""
    fifo = tmp_path / "capture.fifo"
    os.mkfifo(fifo)
    writer = subprocess.Popen(["sh", "-c", f"cat '{capture}' > '{fifo}'"])  # as `tcpdump -w` would
    frames = list(lidarnn.open(fifo))
    writer.wait(timeout=60)
    ref = list(lidarnn.open(capture))
    assert len(frames) == len(ref)
    assert all(np.array_equal(a.raw_distance, b.raw_distance) for a, b in zip(frames, ref))
    r = subprocess.run(
        f"cat '{capture}' | '{sys.executable}' -m lidarnn info /dev/stdin --json",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert '"frames": %d' % len(ref) in r.stdout


@pytest.mark.parametrize(
    "args,match,code",
    [  # a flag's own value: bad usage (64); values checked together or by the core: 2
        (["--cache-mib", "-1"], "--cache-mib", 64),
        (["--max-bases", "0"], "--max-bases", 64),
        (["--distance-resolution-m", "-1"], "distance_resolution_m", 2),
        (["--distance-resolution-m", "nan"], "distance_resolution_m", 2),
        (["--min-range-m", "10", "--max-range-m", "5"], "keeps no point", 2),
        (["--data-port", "70000"], "data_port", 2),
        (["--sensor-address", "10.0.0.1"], "applies to live sources", 2),
    ],
)
def test_cli_rejects_bad_values(capture, tmp_path, args, match, code):
    r = run_cli("odometry", capture, "-o", tmp_path / "t.tum", *args)
    assert r.returncode == code, (r.returncode, r.stderr)
    assert match in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize(
    "rel",
    [
        "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap",
        "velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap",
    ],
)
def test_the_readme_loop_skips_partial_sweeps(rel):
    """The README's loop on the (nearly) static VeloView VLP-16 capture: the partial first
    revolution became the world and the base, frames 1-2 were ok 0.8 m off, and the pose ended
    80 m away; on the VLP-32C capture complete frames were ok 2.7-4.3 m off. Now partial sweeps
    are skipped and flagged as such, and the sensor stays where it was."""
    odom = lidarnn.Odometry()
    skipped = []
    for frame in lidarnn.open(real_file(rel)):
        T = odom.register(frame)
        r = odom.results[-1]
        if not frame.meta["complete"]:
            skipped.append(frame.index)
            assert not r.ok and "incomplete revolution" in r.flag
            continue
        assert r.ok, (frame.index, r.flag)
        assert np.linalg.norm(T[:3, 3]) < 0.2, (frame.index, T[:3, 3])
    assert 0 in skipped
    assert odom.cache_stats()["bases"] >= 1
    incl = lidarnn.Odometry(include_incomplete=True)
    first = next(iter(lidarnn.open(real_file(rel))))
    assert incl.register_frame(first).ok  # registered when asked for: the world


def test_a_cache_budget_below_the_bases_is_an_error(frames):
    """A budget of 3 slots never evicted: 22 of 25 frames were flagged "frame cache is full".
    It is refused at the first frame, before anything is cached."""
    slot = lidarnn.Odometry().cache_stats()  # nothing cached yet
    assert slot["slots"] == 0
    odom = lidarnn.Odometry(cache_bytes=3 * 30 * frames[0].valid.size)
    with pytest.raises(lidarnn.Error, match=r"max_bases \+ 1 = 6 are needed"):
        odom.register(frames[0])
    assert odom.cache_stats()["occupied"] == 0
    assert (
        lidarnn.Odometry(max_bases=2, cache_bytes=3 * 30 * frames[0].valid.size).register(frames[0])
        is not None
    )
