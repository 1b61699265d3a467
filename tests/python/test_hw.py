"""The hardware twin: every RTL module against the C++ integer model, bit for bit
(coordinates, ids, squared distances, computation counts, cycles), end to end on a simulated and
a real frame through the full 20 x 10 design, lint, elaboration-time parameter checks, and a
gate-level run of a small netlist.

The RTL tests need verilator, iverilog and yosys (make deps installs them); without them they
skip, except under CI=true where they fail."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from conftest import real_file

from lidarnn import _core

hw = pytest.importorskip("lidarnn.hw")

SMALL = {"rows": 3, "lanes": 4, "bases": 2, "addr_bits": 9, "qfifo_depth": 2, "rfifo_depth": 2}


def need(*tools):
    missing = [t for t in tools if not shutil.which(t)]
    if missing:
        if os.environ.get("CI") == "true":
            pytest.fail(f"hardware tools missing under CI: {missing}")
        pytest.skip(f"hardware tools missing: {missing} (make deps)")


def random_case(prm, n_queries, seed, positions=300, keep=0.85):
    """Bases on a ring of storage positions (neighbouring positions are near in space, as in a
    sensor's storage order) and queries near them."""
    rng = np.random.default_rng(seed)
    bases = []
    for _ in range(prm["bases"]):
        keepm = rng.random(positions) < keep
        a = 2 * np.pi * np.arange(positions) / positions
        xyz = np.stack([10000 * np.cos(a), -10000 * np.sin(a), np.zeros(positions)], 1)
        xyz += rng.normal(0, 150, xyz.shape)
        xyz = xyz[keepm].astype(np.int32)
        cell = np.nonzero(keepm)[0].astype(np.uint32)
        first = np.searchsorted(np.nonzero(keepm)[0], np.arange(positions)).astype(np.uint32)
        first[first >= len(cell)] = 0
        bases.append((np.ascontiguousarray(xyz), cell, first))
    pos = rng.integers(0, positions, n_queries).astype(np.uint32)
    a = 2 * np.pi * pos / positions
    q = np.stack([10000 * np.cos(a), -10000 * np.sin(a), np.zeros(n_queries)], 1)
    q = np.ascontiguousarray((q + rng.normal(0, 300, q.shape)).astype(np.int32))
    return bases, np.arange(n_queries, dtype=np.uint32), pos, q


def run_array(tmp_path, prm, cfg, n_queries, seed, simulator="iverilog", netlist=None):
    bases, qid, pos, q = random_case(prm, n_queries, seed)
    model = _core.hw_array_simulate(prm, bases, cfg, qid, pos, q, str(tmp_path))
    ref = _core.hw_array_reference(prm, bases, cfg, qid, pos, q)
    # the cycle model gives the functional search's answer for every query
    order = np.argsort(model["qid"])
    for k in ("found", "sq_dist_mm2", "base", "cell", "computations"):
        assert np.array_equal(model[k][order], ref[k]), k
    r = hw.run_bench("array", tmp_path, prm, simulator, netlist=netlist)
    expect = (tmp_path / "expect.txt").read_text().splitlines()
    cmp = hw.compare_lines(r["lines"], expect)
    assert cmp["differ"] == 0, cmp["first"]
    assert cmp["lines"] == n_queries
    return model


@pytest.mark.parametrize(
    "cfg",
    [
        {"nnt_enable": True, "nnt_mm2": 200**2, "lookahead": 3, "ready_period": 3},
        {"nnt_enable": True, "nnt_mm2": 350**2, "lookahead": 1, "ready_period": 0},
        {"nnt_enable": False, "lookahead": 50, "ready_period": 2},
    ],
    ids=["nnt-stall", "nnt-short-lookahead", "brute-force"],
)
def test_array_rtl_equals_model(tmp_path, cfg):
    need("iverilog")
    m = run_array(tmp_path, SMALL, cfg, 40, seed=7)
    if not cfg["nnt_enable"]:
        assert int(m["cycles"]) >= _core.hw_brute_force_cycles(SMALL, 40, 1)  # sanity: ran
    else:
        assert m["computations"].min() < m["computations"].max()  # early stops happened


def test_brute_force_cycles_rtl(tmp_path):
    """Brute force takes t = p n / (i k) plus the stated fill and drain, in the RTL too."""
    need("iverilog")
    cfg = {"nnt_enable": False, "lookahead": 50}
    bases, qid, pos, q = random_case(SMALL, 12, seed=9)
    model = _core.hw_array_simulate(SMALL, bases, cfg, qid, pos, q, str(tmp_path))
    max_n = max(len(b[1]) for b in bases)
    assert int(model["cycles"]) == _core.hw_brute_force_cycles(SMALL, 12, max_n)
    r = hw.run_bench("array", tmp_path, SMALL, "iverilog")
    last_cycle = int(r["lines"][-1].split()[-1])
    assert last_cycle + 1 == _core.hw_brute_force_cycles(SMALL, 12, max_n)


def _pose(x, y, yaw_deg):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


@pytest.fixture(scope="module")
def sim_frames(tmp_path_factory):
    """Three frames of a standing RS-16 (range noise 1 cm) mounted at a non-trivial pose: every
    query has a neighbour within the NNT, so a whole frame runs in seconds. (A moving drive
    walks every base entirely for the queries that find none: millions of cycles, see the
    README's figures; `lidarnn hw simulate` runs such frames.)"""
    from lidarnn.sim import simulate

    path = tmp_path_factory.mktemp("hwsim") / "still.pcap"
    simulate(path, frames=4, speed_mps=0.0, yaw_rate_dps=0.0, noise_m=0.01, seed=21)
    frames = hw.read_frames(path, 3)
    T = _pose(812.345, -4031.5, 33.3)
    T[2, 3] = 1.8
    return frames, [T] * 3


def test_poses_at_frames_from_tum(sim_frames, tmp_path):
    """`hw simulate --tum`: each frame gets the pose nearest its start (Frame.start_ns), with
    the quaternion normalised (here written twice its unit length)."""
    frames, _ = sim_frames
    starts_ns = [f.start_ns for f in frames]
    c, s = np.cos(np.radians(15)), np.sin(np.radians(15))
    lines = []
    for k, t_ns in enumerate(starts_ns):
        for dt_ns, x in ((-40_000_000, -1.0), (3_000_000, float(k)), (45_000_000, -2.0)):
            t = t_ns + dt_ns
            lines.append(f"{t // 10**9}.{t % 10**9:09d} {x} 0 0 0 0 {2 * s} {2 * c}")
    tum = tmp_path / "poses.tum"
    tum.write_text("\n".join(lines) + "\n")
    poses = hw.poses_at_frames(tum, frames)
    for k, T in enumerate(poses):
        assert T[0, 3] == k
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(
            T[:2, :2],
            [
                [np.cos(np.radians(30)), -np.sin(np.radians(30))],
                [np.sin(np.radians(30)), np.cos(np.radians(30))],
            ],
            atol=1e-12,
        )
    tum.write_text("# no poses\n")
    with pytest.raises(ValueError, match="no poses"):
        hw.poses_at_frames(tum, frames)


def test_end_to_end_simulated_frame(tmp_path, sim_frames):
    """One simulated RS-16 frame through converter -> transform -> 20 x 10 array (Verilator),
    two earlier frames as bases, every query's result and cycle equal to the model's."""
    need("verilator")
    frames, poses = sim_frames
    e = hw.end_to_end(
        frames[:2],
        poses[:2],
        frames[2],
        poses[2],
        tmp_path,
        nnt_m=0.2,
        simulator="verilator",
        ready_period=7,
    )
    assert e.queries > 10000
    assert e.agreement["differ"] == 0, e.agreement["first"]
    assert e.agreement["lines"] == e.queries


def test_end_to_end_real_frame(tmp_path):
    """One real Helios-16P frame (horizontal offsets: the converter's theta != alpha path)
    against the two frames before it (static sensor: identity poses)."""
    need("verilator")
    path = real_file("robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap")
    frames = hw.read_frames(path, 3)
    I = np.eye(4)
    e = hw.end_to_end(frames[:2], [I, I], frames[2], I, tmp_path, nnt_m=0.1, simulator="verilator")
    assert e.queries > 20000
    assert e.agreement["differ"] == 0, e.agreement["first"]


def test_converter_rtl_equals_model(tmp_path, sim_frames):
    """coord_convert on real Helios slots (per-channel horizontal offsets) and simulated RS-16
    slots: x, y, z bit for bit, one point per cycle, latency 6."""
    need("iverilog")
    frames, _ = sim_frames
    todo = [("sim", frames[0])]
    try:
        path = real_file("robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap")
        todo.append(("real", hw.read_frames(path, 1)[0]))
    except pytest.skip.Exception:
        pass
    for name, f in todo:
        d = tmp_path / name
        d.mkdir()
        # a slice of columns keeps Icarus quick: 300 columns x 16 rings
        sub = _columns(f, 0, 300)
        hw.hw_frame(sub).write_convert_vectors(str(d))
        r = hw.run_bench("convert", d, {}, "iverilog")
        expect = (d / "conv_expect.txt").read_text().splitlines()
        assert len(r["lines"]) == len(expect)
        for i, (g, e) in enumerate(zip(r["lines"], expect)):
            *vals, cyc = g.split()
            assert " ".join(vals) == e, (name, i, g, e)
            assert int(cyc) == i + 6


def _columns(f, c0, c1):
    from dataclasses import replace

    sl = (slice(None), slice(c0, c1))
    return replace(
        f,
        xyz=f.xyz[sl],
        valid=f.valid[sl],
        raw_distance=f.raw_distance[sl],
        azimuth_cdeg=f.azimuth_cdeg[sl],
        **{
            k: getattr(f, k)[sl]
            for k in ("intensity", "stamp_ns")
            if getattr(f, k, None) is not None
        },
    )


def test_transform_rtl_equals_model(tmp_path, sim_frames):
    need("iverilog")
    frames, _ = sim_frames
    T = _pose(-123.4567, 987.6543, 137.0)
    T[:3, :3] = T[:3, :3] @ np.array(
        [[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]]
    )
    hw.hw_frame(_columns(frames[0], 0, 200), T).write_transform_vectors(str(tmp_path))
    r = hw.run_bench("transform", tmp_path, {}, "iverilog")
    expect = (tmp_path / "xf_expect.txt").read_text().splitlines()
    assert len(r["lines"]) == len(expect) > 1000
    for i, (g, e) in enumerate(zip(r["lines"], expect)):
        x, y, z, tag, cyc = g.split()
        assert f"{x} {y} {z}" == e and int(tag) == i and int(cyc) == i + 4, (i, g, e)


def test_lint_clean():
    need("verilator")
    d = hw.hw_dir()
    files = [str(d / f) for f in hw.RTL + hw.FRONT]
    r = subprocess.run(
        ["verilator", "--lint-only", "-Wall", "--top-module", "lidarnn_top"] + files,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0 and r.stdout + r.stderr == "", r.stdout + r.stderr


BAD = {"LANES": 7, "BASES": 5}


def test_bad_parameters_fail_elaboration(tmp_path):
    """LANES not a multiple of BASES stops all three tools at elaboration, naming the rule."""
    need("verilator", "iverilog", "yosys")
    d = hw.hw_dir()
    files = [str(d / f) for f in hw.RTL]
    rule = "nn_param_check_failed_lanes_must_be_a_multiple_of_bases"
    runs = {
        "verilator": [
            "verilator",
            "--lint-only",
            "--top-module",
            "nn_array",
            *[f"-G{k}={v}" for k, v in BAD.items()],
            *files,
        ],
        "iverilog": [
            "iverilog",
            "-g2005",
            "-o",
            str(tmp_path / "x.vvp"),
            "-s",
            "nn_array",
            *[f"-Pnn_array.{k}={v}" for k, v in BAD.items()],
            *files,
        ],
        "yosys": [
            "yosys",
            "-q",
            "-p",
            f"read_verilog -defer {' '.join(files)}; chparam "
            + " ".join(f"-set {k} {v}" for k, v in BAD.items())
            + " nn_array; hierarchy -check -top nn_array",
        ],
    }
    for name, cmd in runs.items():
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode != 0, name
        assert rule in r.stdout + r.stderr, (name, r.stdout + r.stderr)
    # and the good parameters elaborate in all three
    ok = subprocess.run(
        [
            "yosys",
            "-q",
            "-p",
            f"read_verilog -defer {' '.join(files)}; chparam "
            "-set LANES 10 -set BASES 5 nn_array; hierarchy -check -top nn_array",
        ],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr


def test_gate_level_small_netlist(tmp_path):
    """yosys synth_xilinx netlist of a small array, simulated with yosys' Xilinx cell models
    (in Verilator: Icarus runs these models at about one cycle per second), passes the same
    bit-exact test as the RTL."""
    need("verilator", "yosys")
    prm = dict(SMALL, rows=2, lanes=2)  # 4 distance units: synthesis in about a minute
    rep = hw.synthesize(prm, top="nn_array", out=tmp_path / "synth", netlist=True)
    assert rep["dsp"] == 3 * prm["rows"] * prm["lanes"]  # three DSP48E1 per distance unit
    vec = tmp_path / "vec"
    vec.mkdir()
    cfg = {"nnt_enable": True, "nnt_mm2": 200**2, "lookahead": 3, "ready_period": 3}
    run_array(
        vec, prm, cfg, 25, seed=5, simulator="verilator", netlist=tmp_path / "synth" / "netlist.v"
    )
    # `lidarnn hw report` reads a synthesis folder's report
    import io
    import json
    from contextlib import redirect_stdout
    from lidarnn.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["hw", "report", "--json", "--out", str(tmp_path / "synth")]) == 0
    r = json.loads(buf.getvalue())
    assert {"lut", "ff", "dsp", "bram", "carry4", "fits"} <= set(r) and r["fits"] is True
    assert r["lut"] > 0 and r["ff"] > 0 and r["carry4"] > 0
    buf = io.StringIO()
    with redirect_stdout(buf):
        main(["hw", "report", "--out", str(tmp_path / "synth")])
    assert "DSP48E1" in buf.getvalue() and "No timing closure" in buf.getvalue()


def test_precision_vs_float(sim_frames):
    """What the integer formats cost against the float engines, on 300 columns of the
    simulated frames (bases and queries share the columns, so storage positions agree)."""
    frames, poses = sim_frames
    sub = [_columns(f, 0, 300) for f in frames]
    p = hw.precision_vs_float(sub[:2], poses[:2], sub[2], poses[2], nnt_m=0.2)
    # conversion (< 0.9 mm, formats.hpp) plus the transform's 0.5 mm rounding, per axis
    assert p["coord_err_vs_float64_mm"]["max"] < 1.5
    assert p["coord_err_vs_float_path_mm"]["rms"] < 0.6
    # an integer answer can differ only by a near tie: both points' errors, at most
    # 2 * 2 * sqrt(3) * 1.5 mm farther than the float answer
    e = p["nn_exact"]
    assert e["queries"] > 3000
    assert e["excess_mm_max"] <= 2 * 2 * np.sqrt(3) * 1.5
    assert e["differ_fraction"] < 0.25


def test_cli_simulate_model_only(sim_frames, tmp_path, capsys):
    """`lidarnn hw simulate` on a capture (model only here; the RTL runs in the end-to-end
    tests): cycles, latency, computations."""
    import json
    from lidarnn.cli import main
    from lidarnn.sim import simulate

    path = tmp_path / "still.pcap"
    simulate(path, frames=3, speed_mps=0.0, seed=4)
    assert main(["hw", "simulate", str(path), "--bases", "1", "--simulator", "none", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["queries"] > 10000 and r["cycles"] > r["queries"] / 20
    assert r["latency_ms_at_200MHz"] == pytest.approx(r["cycles"] / 200e3)
    assert r["brute_force_cycles"] > r["cycles"]
    assert main(["hw", "simulate", str(path), "--bases", "7"]) != 0  # clear error, no trace


def test_bad_input_is_a_clear_error():
    with pytest.raises(Exception, match="lanes"):
        _core.hw_array_simulate(
            {"lanes": 7},
            [],
            {},
            np.zeros(0, np.uint32),
            np.zeros(0, np.uint32),
            np.zeros((0, 3), np.int32),
        )
    bases, qid, pos, q = random_case(SMALL, 3, seed=1)
    with pytest.raises(Exception, match="lookahead"):
        _core.hw_array_simulate(SMALL, bases, {"lookahead": 0}, qid, pos, q)


def test_report_without_a_cached_synthesis_asks_for_run(tmp_path, capsys):
    # a 30-40 minute synthesis is never started by a plain `hw report`
    from lidarnn.cli import main

    assert main(["hw", "report", "--out", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "no synthesis report in" in err and "--run" in err
    assert not (tmp_path / "none").exists()
