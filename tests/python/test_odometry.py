"""Issue C: the odometry pipeline (Python API, CLI, trajectory files, live UDP) on simulated
drives with exact ground truth and on real frames moved by known transforms."""

from __future__ import annotations

import json
import threading
from dataclasses import replace

import numpy as np
import pytest

import lidarnn
from lidarnn import _core, evaluation, pipeline
from lidarnn.frame import Frame  # noqa: F401 - the type the tests build
from lidarnn.odometry import Odometry

from conftest import real_file
from test_sources import _free_offset


@pytest.fixture(scope="session")
def drive(tmp_path_factory):
    """12 revolutions at 15 m/s and 45 deg/s (1.5 m and 4.5 deg per frame), with the truth."""
    from lidarnn.sim import simulate

    d = tmp_path_factory.mktemp("drive")
    simulate(
        d / "drive.pcap",
        frames=12,
        speed_mps=15.0,
        yaw_rate_dps=45.0,
        seed=5,
        tum_path=d / "gt.tum",
    )
    return d / "drive.pcap", d / "gt.tum"


def test_odometry_follows_a_fast_simulated_drive(drive):
    pcap, gt = drive
    r = pipeline.run(pcap)
    assert len(r.results) == 12 and all(x.ok for x in r.results)
    acc = evaluation.evaluate(r.stamps_ns, r.poses, *evaluation.read_tum(gt))
    # stated bound (README): ATE under 5 cm and drift under 1 % on this 17 m drive
    assert acc["ate_m"] < 0.05, acc
    assert acc["drift_pct"] < 1.0, acc
    assert np.allclose(r.poses[0], np.eye(4))
    # Coarse-to-fine cut-offs from the prediction errors: the second frame's is the whole first
    # motion (no velocity known yet) and must not count, or it kept the first cut-off wide and
    # the iterations many for five frames (10, 10, 9, 6, 5 on frames 3-7); once the velocity is
    # known every frame needs a few (measured: 3).
    assert max(x.iterations for x in r.results[3:]) <= 6, [x.iterations for x in r.results]
    assert r.cache["bases"] <= 5 and r.cache["allocated_bytes"] <= r.cache["budget_bytes"]
    table = r.stage_table()
    for stage in ("decode", "convert", "search", "solve", "transform", "total"):
        assert table[stage]["median"] >= 0 and table[stage]["p99"] >= table[stage]["median"]


@pytest.fixture(scope="module")
def street5(tmp_path_factory):
    """16 revolutions down the straight street at 5 m/s, with the truth."""
    from lidarnn.sim import simulate

    d = tmp_path_factory.mktemp("street5")
    simulate(
        d / "s.pcap",
        frames=16,
        scene="street",
        speed_mps=5.0,
        yaw_rate_dps=0.0,
        seed=3,
        tum_path=d / "s.tum",
    )
    return d / "s.pcap", d / "s.tum"


def test_straight_drive_does_not_oscillate(street5):
    # A straight street at 5 m/s: along it the scene constrains the match least, so the
    # deskew's velocity feeds back into the pose there. Deskewing to the start of each sweep
    # made that feedback an oscillation growing from 3 mm to 15 cm per frame in 20 frames; the
    # error of every frame-to-frame motion stays under 1.5 cm now (measured: under 6 mm).
    pcap, tum = street5
    r = pipeline.run(pcap)
    gt_stamps, gt_poses = evaluation.read_tum(tum)
    ei, gi = evaluation.associate(r.stamps_ns, gt_stamps)
    assert len(ei) == 16 and all(x.ok for x in r.results)
    E, G = r.poses[ei], gt_poses[gi]
    err = [
        np.linalg.norm(
            (np.linalg.inv(np.linalg.inv(G[i]) @ G[i + 1]) @ (np.linalg.inv(E[i]) @ E[i + 1]))[
                :3, 3
            ]
        )
        for i in range(len(E) - 1)
    ]
    assert max(err) < 0.015, np.round(err, 4)
    # On this drive a neighbour switching between two base points made ICP step back and forth
    # by 0.34 mm until max_iterations (30 on the eighth frame, 35 over the stages of the fourth);
    # such a two-step cycle counts as converged now, so every frame converges, in few iterations.
    assert all(x.converged for x in r.results[1:]), [x.iterations for x in r.results]
    assert max(x.iterations for x in r.results) <= 20, [x.iterations for x in r.results]


def test_coarse_stages_match_a_subset(street5):
    # The second frame is matched before any motion is known: coarse-to-fine from a 4 m cut-off.
    # With coarse_stride 4 (an option, off by default: see OdometryConfig) its coarse stages
    # search a quarter of the queries (fewer distance computations), the last stage all of them,
    # and the trajectory is as good as with every query in every stage.
    pcap, tum = street5
    gt = evaluation.read_tum(tum)
    runs = {s: pipeline.run(pcap, {"coarse_stride": s}, max_frames=6) for s in (1, 4)}
    assert runs[4].results[1].computations < 0.8 * runs[1].results[1].computations
    assert runs[4].results[1].queries == runs[1].results[1].queries
    for s, r in runs.items():
        assert all(x.ok for x in r.results), s
        acc = evaluation.evaluate(r.stamps_ns, r.poses, *gt)
        assert acc["ate_m"] < 0.01, (s, acc)
    with pytest.raises(lidarnn.Error, match="coarse_stride"):
        Odometry(coarse_stride=0)


def test_third_frame_tries_its_prediction_first(drive):
    # The third frame is the first with a constant-velocity prediction, but no prediction error
    # is known yet, so the stages would start at the 4 m cut-off. The last stage alone, from
    # the prediction, is tried first and kept if it converged near it (measured on this drive:
    # 4 iterations against 10, the same trajectory).
    pcap, tum = drive
    gt = evaluation.read_tum(tum)
    runs = {
        t: pipeline.run(pcap, {"first_prediction_trial": t}, max_frames=6) for t in (True, False)
    }
    assert runs[True].results[2].iterations <= 6 < runs[False].results[2].iterations
    assert runs[True].results[2].computations < 0.7 * runs[False].results[2].computations
    for t, r in runs.items():
        assert all(x.ok for x in r.results), t
        assert evaluation.evaluate(r.stamps_ns, r.poses, *gt)["ate_m"] < 0.02, t
    # A sudden stop: the third frame is the second seen again, 1.5 m behind its prediction. The
    # trial does not stay near the prediction, so it is dropped, and the stages find the pose.
    frames = [f for f in lidarnn.open(pcap) if f.meta.get("complete")]
    odo = Odometry(deskew=False)
    odo.register(frames[0])
    T1 = odo.register(frames[1])
    stop = replace(frames[1], index=2, start_ns=frames[1].start_ns + 100_000_000)
    T2 = odo.register(stop)
    assert odo.results[-1].ok
    assert np.linalg.norm(T2[:3, 3] - T1[:3, 3]) < 0.01, (T1[:3, 3], T2[:3, 3])


def _yawed(T, dx_m, yaw_deg):
    a = np.radians(yaw_deg)
    D = np.eye(4)
    D[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    D[0, 3] = dx_m
    return T @ D


def test_a_pose_guess_replaces_the_prediction(drive):
    # A guess from another source (wheel odometry, an IMU) starts the second frame's match,
    # which otherwise has no motion known and runs the coarse stages from 4 m.
    pcap, tum = drive
    frames = [f for f in lidarnn.open(pcap) if f.meta.get("complete")][:2]
    gst, gT = evaluation.read_tum(tum)
    at = [gT[np.argmin(np.abs(gst - f.meta["stamp_ns"]))] for f in frames]
    truth = np.linalg.inv(at[0]) @ at[1]  # in the odometry's world: the first frame's pose
    plain = Odometry()
    plain.register(frames[0])
    T_plain = plain.register(frames[1])
    runs = {}
    for name, guess in (("good", _yawed(truth, 0.05, 0.3)), ("far", _yawed(truth, 1.5, 0.0))):
        odo = Odometry()
        odo.register(frames[0])
        runs[name] = (odo.register(frames[1], guess), odo.results[1])
    p, good, far = plain.results[1], runs["good"][1], runs["far"][1]
    assert good.ok and far.ok
    # measured: 4 iterations and 54,146 computations against 13 and 193,289 (far: 21 and
    # 369,067, the trial's and the stages')
    assert good.iterations <= p.iterations - 4 and good.computations < 0.5 * p.computations
    # 1.5 m off: the fine stage's trial does not stay near the guess; the stages find the pose
    for T in (runs["good"][0], runs["far"][0]):
        assert np.linalg.norm(T[:3, 3] - T_plain[:3, 3]) < 1e-3
    # (the two sweeps are matched as measured, both skewed alike; measured: 31 mm from the truth)
    assert np.linalg.norm(T_plain[:3, 3] - truth[:3, 3]) < 0.06
    # bad guesses: an error before anything is registered, and the odometry goes on
    odo = Odometry()
    odo.register(frames[0])
    with pytest.raises(ValueError, match="4 x 4"):
        odo.register(frames[1], truth[:3])
    for bad in (np.full((4, 4), np.nan), 2.0 * truth):
        with pytest.raises(lidarnn.Error, match="rigid|orthonormal"):
            odo.register(frames[1], bad)
    assert len(odo.results) == 1
    assert np.linalg.norm(odo.register(frames[1])[:3, 3] - T_plain[:3, 3]) < 1e-6
    # on the first frame, the guess is its pose
    assert np.allclose(Odometry().register(frames[0], truth), truth)


def test_fast_drive_to_the_end_of_the_street_keeps_every_frame(tmp_path):
    # 20 m/s and 30 deg/s for 30 frames: past the 20th the scan overlaps its bases little.
    # Measured there: a base every 2 m instead of 1 m lost the drive (6.8 m ATE, 9 frames
    # flagged), and coarse stages on a quarter of the queries alone flagged a frame (13
    # correspondences); such a stage now runs again on every query.
    from lidarnn.sim import simulate

    simulate(
        tmp_path / "f.pcap",
        frames=30,
        scene="street",
        speed_mps=20.0,
        yaw_rate_dps=30.0,
        seed=3,
        tum_path=tmp_path / "f.tum",
    )
    for cfg in ({}, {"coarse_stride": 4}):
        r = pipeline.run(tmp_path / "f.pcap", cfg)
        assert len(r.results) == 30
        assert [i for i, x in enumerate(r.results) if not x.ok] == [], (
            cfg,
            [x.flag for x in r.results],
        )
        acc = evaluation.evaluate(r.stamps_ns, r.poses, *evaluation.read_tum(tmp_path / "f.tum"))
        assert acc["ate_m"] < 0.05, (cfg, acc)  # measured: 18 mm both


@pytest.mark.parametrize("engine,frames", [("kdtree", 6), ("paper", 2)])
def test_other_engines_drive_too(drive, engine, frames):
    # the paper engine walks far in storage order for queries whose neighbour is elsewhere
    # (its nature, measured in BENCHMARK.md): two frames keep it short here
    pcap, gt = drive
    r = pipeline.run(
        pcap, {"engine": engine, "voxel_m": 2.0 if engine == "paper" else 1.0}, max_frames=frames
    )
    acc = evaluation.evaluate(r.stamps_ns, r.poses, *evaluation.read_tum(gt))
    assert acc["ate_m"] < 0.1, (engine, acc)


def test_exact_and_kdtree_give_the_same_trajectory(drive):
    # both engines are exact: the same pairs, so the same poses to rounding
    pcap, _ = drive
    a = pipeline.run(pcap, {"engine": "exact"}, max_frames=5).poses
    b = pipeline.run(pcap, {"engine": "kdtree"}, max_frames=5).poses
    assert np.abs(a - b).max() < 1e-9


def test_combined_and_per_base_engines_give_the_same_trajectory(drive):
    # one engine over all bases vs one per base merged by the tie rule: the same pairs
    pcap, _ = drive
    a = pipeline.run(pcap, {"combined_engine": True}, max_frames=5).poses
    b = pipeline.run(pcap, {"combined_engine": False}, max_frames=5).poses
    assert (a == b).all()


def _moved(frame: Frame, T: np.ndarray, index: int) -> Frame:
    """The same scan taken from pose T (the points expressed in the moved sensor frame)."""
    Ti = np.linalg.inv(T)
    xyz = frame.xyz.astype(np.float64) @ Ti[:3, :3].T + Ti[:3, 3]
    return replace(
        frame,
        xyz=xyz.astype(np.float32),
        stamp_ns=frame.stamp_ns + 100_000_000,
        index=index,
        meta={},
        start_ns=frame.stamp + 100_000_000,
        end_ns=frame.stamp + 100_000_000,
        complete=True,
    )


def _rot(yaw_deg: float, t) -> np.ndarray:
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:3, 3] = t
    return T


@pytest.mark.parametrize(
    "rel,T",
    [
        ("velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap", _rot(5.0, [0.5, 0.2, 0.0])),
        ("velodyne-hdl32e-veloview/monterey-first-100-packets.pcap", _rot(-3.0, [1.0, -0.4, 0.05])),
    ],
)
def test_real_frames_moved_by_a_known_transform(rel, T):
    frame = next(f for f in lidarnn.open(real_file(rel)) if f.meta.get("complete"))
    odo = Odometry(deskew=False, voxel_m=0.5)
    assert np.allclose(odo.register(frame), np.eye(4))
    est = odo.register(_moved(frame, T, 1))
    err = np.linalg.inv(T) @ est
    assert np.linalg.norm(err[:3, 3]) < 0.01  # 1 cm
    assert np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1))) < 0.05


def test_bad_frames_are_flagged_and_the_loop_goes_on(drive):
    pcap, _ = drive
    frames = [f for f in lidarnn.open(pcap) if f.meta.get("complete")][:4]
    odo = Odometry()
    odo.register(frames[0])
    empty = replace(
        frames[1], xyz=np.full_like(frames[1].xyz, np.nan), valid=np.zeros_like(frames[1].valid)
    )
    r = odo.register_frame(empty)
    assert not r.ok and "no valid cell" in r.flag
    # a scan of somewhere else entirely: nothing within the cut-offs
    far = replace(frames[2], xyz=frames[2].xyz + np.float32(1e4))
    r = odo.register_frame(far)
    assert not r.ok and "too few correspondences" in r.flag
    r = odo.register_frame(frames[3])
    assert r.ok, r.flag
    other_grid = replace(
        frames[3],
        xyz=frames[3].xyz[:, :100].copy(),
        valid=frames[3].valid[:, :100].copy(),
        stamp_ns=frames[3].stamp_ns[:, :100].copy(),
        intensity=frames[3].intensity[:, :100].copy(),
        second=None,
        raw_distance=None,
        azimuth_cdeg=None,
        index=99,
    )
    # another grid (a slice of the sweep here) is re-projected onto the bases' grid, not flagged
    r = odo.register_frame(other_grid)
    assert r.reprojected and r.ok, r.flag
    assert len(odo.poses) == 5


def test_bad_configuration_is_an_error():
    with pytest.raises(TypeError, match="unknown odometry option"):
        Odometry(nonsense=1)
    with pytest.raises(lidarnn.Error, match="unknown engine"):
        Odometry(engine="octree")
    with pytest.raises(lidarnn.Error, match="metric"):
        Odometry(metric="plane_to_plane")
    with pytest.raises(lidarnn.Error, match="finite"):
        Odometry(T_world_first=np.full((4, 4), np.nan))
    with pytest.raises(lidarnn.Error):
        Odometry(max_correspondence_m=0)


def test_trajectory_files_round_trip(tmp_path, drive):
    pcap, _ = drive
    r = pipeline.run(pcap, max_frames=4)
    evaluation.write_trajectory(tmp_path / "t.tum", r.stamps_ns, r.poses, "tum")
    st, P = evaluation.read_tum(tmp_path / "t.tum")
    assert (st == r.stamps_ns).all() and np.abs(P - r.poses).max() < 1e-8
    evaluation.write_trajectory(tmp_path / "t.kitti", r.stamps_ns, r.poses, "kitti")
    K = np.loadtxt(tmp_path / "t.kitti").reshape(-1, 3, 4)
    assert np.abs(K - r.poses[:, :3, :]).max() < 1e-8
    (tmp_path / "bad.tum").write_text("1.0 2 3\n")
    with pytest.raises(ValueError, match="8 numbers"):
        evaluation.read_tum(tmp_path / "bad.tum")


def test_cli_odometry(tmp_path, drive, capsys):
    from lidarnn.cli import main

    pcap, gt = drive
    out, png = tmp_path / "traj.txt", tmp_path / "odo.png"
    assert (
        main(
            [
                "odometry",
                str(pcap),
                "-o",
                str(out),
                "--ground-truth",
                str(gt),
                "--plot",
                str(png),
                "--json",
                "--max-frames",
                "6",
                "--format",
                "kitti",
            ]
        )
        == 0
    )
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == 6 and s["flagged"] == 0 and s["accuracy"]["ate_m"] < 0.05
    assert set(s["stages_ms"]) >= {"decode", "convert", "transform", "search", "solve", "total"}
    assert np.loadtxt(out).shape == (6, 12) and png.stat().st_size > 10_000
    assert main(["odometry", str(tmp_path / "missing.pcap"), "-o", str(out)]) == 2


def test_a_prior_guesses_every_frame_it_covers(tmp_path, drive, capsys):
    # Sensor poses from another source, in another world frame (here the truth moved by 100 m and
    # 90 deg, and sampled at 5 Hz so each frame's pose is interpolated): each frame starts from
    # the last pose moved by the prior's motion.
    from lidarnn.cli import main

    pcap, tum = drive
    gst, gT = evaluation.read_tum(tum)
    W = np.eye(4)
    W[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    W[:3, 3] = [100.0, -20.0, 3.0]
    keep = slice(0, 8, 2)  # the first 7 frames' span only: frames past it are predicted
    prior = pipeline.Prior(gst[keep], W @ gT[keep])
    at = prior.at(int(gst[1]))  # halfway: the constant twist between its neighbours
    assert np.linalg.norm(at[:3, 3] - (W @ gT[1])[:3, 3]) < 0.01
    assert prior.at(int(gst[0]) - 1) is None and prior.motion(int(gst[6]), int(gst[7])) is None
    plain = pipeline.run(pcap, max_frames=10)
    guided = pipeline.run(pcap, max_frames=10, prior=prior)
    st = plain.stamps_ns
    inside = (st >= gst[0]) & (st <= gst[6])
    covered = int(np.sum(inside[1:] & inside[:-1]))
    assert covered >= 4 and (guided.guessed, guided.unguessed) == (covered, len(st) - 1 - covered)
    assert all(x.ok for x in guided.results)
    # the second frame skips its coarse stages; the trajectory stays as accurate
    assert guided.results[1].iterations < plain.results[1].iterations
    acc = {
        n: evaluation.evaluate(r.stamps_ns, r.poses, gst, gT)["ate_m"]
        for n, r in (("plain", plain), ("guided", guided))
    }
    assert acc["guided"] < 0.03 and acc["plain"] < 0.03, acc
    out = tmp_path / "traj.tum"
    evaluation.write_trajectory(tmp_path / "prior.tum", gst[keep], W @ gT[keep], "tum")
    assert (
        main(
            [
                "odometry",
                str(pcap),
                "-o",
                str(out),
                "--prior",
                str(tmp_path / "prior.tum"),
                "--max-frames",
                "10",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["prior"]["guessed"] == covered
    with pytest.raises(ValueError, match="increasing"):
        pipeline.Prior(gst[[1, 0]], gT[[1, 0]])
    with pytest.raises(ValueError, match="4, 4"):
        pipeline.Prior(gst, gT[:, :3])
    bad = gT.copy()
    bad[3, 0, 0] = np.nan
    with pytest.raises(ValueError, match="prior pose 3 is not a finite rigid"):
        pipeline.Prior(gst, bad)
    (tmp_path / "short.tum").write_text("1.0 0 0 0 0 0 0 1\n")  # one pose: a clear error, exit 2
    assert (
        main(["odometry", str(pcap), "-o", str(out), "--prior", str(tmp_path / "short.tum")]) == 2
    )
    assert "at least two poses" in capsys.readouterr().err


@pytest.mark.parametrize("rate", [1.0, 10.0])
def test_live_odometry_loses_no_frame(drive, rate):
    pcap, _ = drive
    ref = pipeline.run(pcap)
    off = _free_offset()
    sent = {}
    stream = lidarnn.open(
        f"udp://127.0.0.1:{6699 + off}", data_port=6699 + off, info_port=7788 + off, timeout_s=1.5
    )  # bound before the sender starts
    t = threading.Thread(
        target=lambda: sent.update(n=_core.replay_udp(str(pcap), "127.0.0.1", rate, off, "")[0])
    )
    t.start()
    live = pipeline.run(stream)
    t.join()
    assert live.stats["packets"] == sent["n"]
    assert live.stats["udp_queue_overflow"] == 0 and live.stats["udp_kernel_drops"] == 0
    assert len(live.results) == len(ref.results)
    assert np.abs(live.poses - ref.poses).max() < 1e-9  # the same frames, the same poses
    assert len(live.latency_ms) == len(live.results)


def test_readme_api_top_level_odometry(drive):
    """The README's usage block: lidarnn.Odometry over lidarnn.open."""
    pcap, _ = drive
    odom = lidarnn.Odometry(engine="exact")
    assert lidarnn.Odometry is Odometry
    complete = []
    for frame in lidarnn.open(str(pcap)):
        T_world_sensor = odom.register(frame)
        complete.append(frame.meta["complete"])
    assert T_world_sensor.shape == (4, 4) and np.isfinite(T_world_sensor).all()
    # every whole revolution registers; the partial last one may be flagged (too few matches)
    assert sum(complete) == 12
    assert all(r.ok for r, c in zip(odom.results, complete) if c)
    assert 1 <= odom.cache_stats()["bases"] <= 5
