"""The CLI: help on every subcommand, --version loads the core, and the demo's path
simulate -> info -> decode, in every output format."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import lidarnn
from lidarnn import formats


def run(*args, check=True):
    r = subprocess.run(
        [sys.executable, "-m", "lidarnn", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if check:
        assert r.returncode == 0, r.stderr
    return r


@pytest.mark.parametrize("sub", [[], ["info"], ["decode"], ["simulate"], ["bench"]])
def test_help(sub):
    r = run(*sub, "--help")
    assert "usage: lidarnn" in r.stdout


def test_version_loads_core():
    r = run("--version")
    assert r.stdout.strip() == f"lidarnn {lidarnn.__version__} (core {lidarnn._core.__version__})"


def test_no_command_is_usage_error():
    r = run(check=False)
    assert r.returncode != 0 and "usage" in r.stderr


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    run("simulate", "-o", d / "s.pcap", "--frames", "2", "--seed", "4", "--tum", d / "gt.tum")
    return d


def test_simulate_writes_ground_truth(capture):
    rows = np.loadtxt(capture / "gt.tum")
    assert rows.shape[1] == 8 and len(rows) >= 3
    assert np.allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0)  # unit quaternions
    assert np.all(np.diff(rows[:, 0]) > 0)


def test_info_json(capture):
    r = run("info", capture / "s.pcap", "--json")
    d = json.loads(r.stdout)
    for k in ["sensor", "packets", "frames", "points", "malformed", "dropped"]:
        assert k in d
    assert d["sensor"] == "rs16" and d["rpm"] == 600 and d["columns"] == 1800
    assert d["frames"] in (2, 3) and d["malformed"] == 0 and d["dropped"] == 0
    assert d["points"] == sum(f.num_valid for f in lidarnn.open(capture / "s.pcap"))


@pytest.mark.parametrize("fmt", ["pcd", "ply", "bin", "npz"])
def test_decode_formats(capture, tmp_path, fmt):
    run("decode", capture / "s.pcap", "-o", tmp_path, "--format", fmt)
    files = sorted(tmp_path.glob(f"frame_*.{fmt}"))
    frames = [f for f in lidarnn.open(capture / "s.pcap") if f.complete]  # partial ones skipped
    assert len(files) == len(frames)
    if fmt == "npz":
        back = formats.read_frame_npz(files[0])
        assert np.array_equal(back.valid, frames[0].valid)
        assert np.array_equal(back.raw_distance, frames[0].raw_distance)
    else:
        xyz, _ = formats.read_points(files[0])
        assert np.allclose(xyz, frames[0].points(), atol=1e-6)


def test_decode_archive(capture, tmp_path):
    out = tmp_path / "all.npz"
    run("decode", capture / "s.pcap", "-o", out, "--archive")
    back = formats.read_archive(out)
    frames = [f for f in lidarnn.open(capture / "s.pcap") if f.complete]
    assert len(back) == len(frames)
    for a, b in zip(back, frames):
        assert np.array_equal(a.stamp_ns, b.stamp_ns) and np.array_equal(a.valid, b.valid)


def test_errors_are_one_line(tmp_path):
    r = run("decode", tmp_path / "nope.pcap", "-o", tmp_path / "x", check=False)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "nope.pcap" in r.stderr


def test_bench_json_rows():
    r = run("bench", "convert", "--seconds", "0.05", "--json")
    rows = json.loads(r.stdout)
    assert {x["engine"] for x in rows} >= {"lidarnn float", "lidarnn fixed", "numpy float32"}
    assert all(x["points_per_s_median"] > 0 for x in rows)


def test_bench_nn_json_rows():
    r = run(
        "bench",
        "nn",
        "--frame-points",
        "14400",
        "--source",
        "sim",
        "--reps",
        "1",
        "--threads",
        "1",
        "--no-peers",
        "--json",
    )
    rows = json.loads(r.stdout)
    assert isinstance(rows, list)
    icp = [x for x in rows if "iterations" in x]  # the measured ICP series (bench_nn.icp_measured)
    rows = [x for x in rows if "iterations" not in x]
    assert {x["engine"] for x in rows} == {
        "lidarnn exact",
        "lidarnn paper",
        "lidarnn kdtree (wrapper over nanoflann)",
        "lidarnn brute",
    }
    assert {x["engine"] for x in icp} == {
        "lidarnn exact",
        "lidarnn exact (hinted)",
        "lidarnn kdtree (wrapper over nanoflann)",
    }
    assert all(x["iterations"] == 10 and x["mismatches"] == 0 for x in icp)
    for x in rows + icp:
        for k in (
            "engine",
            "library",
            "threads",
            "frame_points",
            "bases",
            "build_ms",
            "query_ms",
            "total_ms",
            "mismatches",
        ):
            assert k in x, k
        assert x["frame_points"] == 14400 and x["bases"] == 5
        assert x["machine"]["compiler"] and x["machine"]["brute_peak_pairs_per_s"] > 0
    exact = {x["engine"]: x["mismatches"] for x in rows}
    kdtree = exact["lidarnn kdtree (wrapper over nanoflann)"]
    assert exact["lidarnn exact"] == kdtree == exact["lidarnn brute"] == 0


def test_exit_codes_bad_usage_and_interrupt(monkeypatch, capsys):
    from lidarnn import cli
    from lidarnn.cli import info

    # bad usage: argparse's message and usage line, exit 64 (not 2: that is an input error)
    with pytest.raises(SystemExit) as e:
        cli.main(["info", "x.pcap", "--no-such-flag"])
    assert e.value.code == cli.EXIT_USAGE == 64
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err
    # a missing argument that argparse cannot see alone is bad usage too
    assert cli.main(["odometry", "x.pcap"]) == 64
    assert "-o/--output" in capsys.readouterr().err

    def interrupted(a):
        raise KeyboardInterrupt

    monkeypatch.setattr(info, "cmd_info", interrupted)
    assert cli.main(["info", "x.pcap"]) == cli.EXIT_INTERRUPTED == 130
    assert "interrupted" in capsys.readouterr().err


def test_nothing_decoded_is_an_error_saying_what_was_seen(tmp_path, capture):
    from pcaptools import Datagram, write_pcap

    dns = tmp_path / "dns.pcap"
    write_pcap(dns, [Datagram(b"\x12\x34" + bytes(n), dst_port=53) for n in (40, 60)])
    out = tmp_path / "frames"
    for cmd in (["info", dns], ["decode", dns, "-o", out]):
        r = run(*cmd, check=False)
        line = r.stderr.strip()
        assert r.returncode == 2 and len(line.splitlines()) == 1, r.stderr
        assert "2 UDP datagrams on port 53 (2), 42-62 bytes: no supported sensor (rs16" in line
    assert not out.exists()  # no empty folder left behind
    # a capture of a known sensor read as another, or on a port it does not use
    r = run("info", capture / "s.pcap", "--sensor", "vlp16", check=False)
    assert r.returncode == 2 and "none decoded as vlp16 (--sensor); try --sensor auto" in r.stderr
    r = run("info", capture / "s.pcap", "--data-port", "1234", check=False)
    assert r.returncode == 2 and "ports 6699" in r.stderr and "none on --data-port 1234" in r.stderr


def test_ouster_capture_without_its_metadata_says_so(tmp_path):
    from conftest import real_file

    pcap = real_file("ouster-sdk-pcaps/OS-1-32-G_v2.1.1_1024x10.pcap")
    alone = tmp_path / "alone.pcap"  # no JSON beside it
    alone.write_bytes(pcap.read_bytes())
    r = run("info", alone, check=False)
    assert r.returncode == 2
    assert "UDP datagrams on port 7502" in r.stderr and "--metadata FILE.json" in r.stderr
    d = json.loads(run("info", pcap, "--json").stdout)  # with it beside: decoded (test_ouster.py)
    assert d["sensor"] == "ouster" and d["frames"] == 1


def test_decode_output_name_decides_file_container_or_folder(tmp_path, capture):
    pcap = capture / "s.pcap"
    frames = list(lidarnn.open(pcap))
    complete = [f for f in frames if f.complete]
    partial = [f.index for f in frames if not f.complete]
    assert complete and partial  # the simulated capture starts and ends mid-revolution
    # a single-file format: the first complete frame, or --frame N
    run("decode", pcap, "-o", tmp_path / "one.pcd")
    assert len(formats.read_points(tmp_path / "one.pcd")[0]) == complete[0].num_valid
    run("decode", pcap, "-o", tmp_path / "last.ply", "--frame", complete[-1].index)
    assert len(formats.read_points(tmp_path / "last.ply")[0]) == complete[-1].num_valid
    r = run("decode", pcap, "-o", tmp_path / "p.bin", "--frame", partial[0], check=False)
    assert r.returncode == 2 and "is a partial revolution" in r.stderr
    run("decode", pcap, "-o", tmp_path / "p.bin", "--frame", partial[0], "--include-incomplete")
    assert (tmp_path / "p.bin").stat().st_size == 16 * frames[partial[0]].num_valid
    # a container: every complete frame; a folder: one file per complete frame
    run("decode", pcap, "-o", tmp_path / "all.npz")
    assert [f.index for f in formats.read_archive(tmp_path / "all.npz")] == [
        f.index for f in complete
    ]
    r = run("decode", pcap, "-o", tmp_path / "dir", "--format", "ply")
    assert sorted(p.name for p in (tmp_path / "dir").iterdir()) == [
        f"frame_{f.index:06d}.ply" for f in complete
    ]
    assert f"{len(partial)} partial revolution" in r.stderr and "skipped" in r.stderr
    # PointCloud2: a lone MCAP file, or a sqlite3 bag folder; lidarnn reads both back
    run("decode", pcap, "-o", tmp_path / "all.mcap", "--frame-id", "rslidar")
    run("decode", pcap, "-o", tmp_path / "bag", "--format", "rosbag2")
    for back in (tmp_path / "all.mcap", tmp_path / "bag"):
        got = list(lidarnn.open(back))
        assert [f.num_valid for f in got] == [f.num_valid for f in complete]
    # bad usage: --frame without a single-file output
    assert run("decode", pcap, "-o", tmp_path / "d2", "--frame", 1, check=False).returncode == 64


def test_odometry_says_where_the_plot_went_and_counts_in_words(tmp_path, capture):
    r = run("odometry", capture / "s.pcap", "-o", tmp_path / "t.tum", "--plot", tmp_path / "p")
    assert (tmp_path / "p.png").exists()  # matplotlib's suffix, and the message says it
    assert f"plot -> {tmp_path / 'p.png'}" in r.stdout
    assert "became" not in r.stdout and " 1 bases" not in r.stdout


def test_piped_tables_are_whole(capture):
    # rich fits a table to 80 columns and cuts its cells ("libpc…") unless told the output is
    # not a terminal: piped, every cell is printed whole
    r = run("info", capture / "s.pcap")
    describe = next(line for line in r.stdout.splitlines() if "describe" in line)
    assert str(capture / "s.pcap") in describe and "…" not in r.stdout


def test_progress_lines_when_not_a_terminal(monkeypatch, capsys):
    from lidarnn.cli._common import Progress

    clock = iter(range(0, 100, 3))  # each advance 3 s later
    monkeypatch.setattr("time.monotonic", lambda: float(next(clock)))
    shares = iter([0.1, 0.25, 0.5, 0.75])
    with Progress("registering frames", fraction=lambda: next(shares), every_s=5.0) as p:
        for _ in range(4):
            p.advance()
    lines = capsys.readouterr().err.strip().splitlines()
    # a line only after 5 s have passed: at 6 s (2 frames, 25 %) and at 12 s (4 frames, 75 %)
    assert lines == [
        "registering frames: 2 frames, 0.3 frames/s, 25% done, about 18 s left",
        "registering frames: 4 frames, 0.3 frames/s, 75% done, about 4 s left",
    ]


def test_a_capture_says_how_far_it_is_read(capture):
    s = lidarnn.open(capture / "s.pcap")
    it = iter(s)
    next(it)
    first = s.progress()
    for _ in it:
        pass
    assert 0 < first < 1 and s.progress() == 1.0


def test_a_sensor_override_the_packets_contradict_warns():
    from conftest import real_file

    pcap = real_file("velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap")
    s = lidarnn.open(pcap, sensor="hdl32e")  # old VLP-16 firmware reports the HDL-32E's byte
    list(s)
    assert s.stats()["sensor_override_looks_like_vlp16"] > 32
    r = run("info", pcap, "--sensor", "hdl32e")
    assert "warning: --sensor hdl32e, but" in r.stderr and "look like vlp16's" in r.stderr
    r = run("info", pcap)  # detected, not forced: no such warning
    assert "sensor_override" not in r.stdout and "warning: --sensor" not in r.stderr
