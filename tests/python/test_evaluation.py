"""Ground truth in TUM and KITTI files (KITTI's camera frame through calib.txt's Tr), the
metrics as evo and the KITTI devkit compute them on trajectories with known answers, and the
KISS-ICP-like results folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lidarnn import evaluation as ev

STEP_NS = 100_000_000
T0_NS = 1_700_000_000_123_456_789


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot(axis_angle) -> np.ndarray:
    """Rodrigues."""
    v = np.asarray(axis_angle, dtype=float)
    th = np.linalg.norm(v)
    if th == 0:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def pose(R=np.eye(3), t=(0, 0, 0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def circle(n: int, radius_m: float, turns: float = 1.0) -> np.ndarray:
    """Poses along a planar circle, heading along it."""
    a = np.linspace(0, 2 * np.pi * turns, n, endpoint=False)
    return np.array(
        [pose(rot_z(x + np.pi / 2), (radius_m * np.cos(x), radius_m * np.sin(x), 0)) for x in a]
    )


def straight(n: int, step_m: float) -> np.ndarray:
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, 0, 3] = np.arange(n) * step_m
    return P


def random_walk(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(truth, an estimate drifting from it by small random errors per step)."""
    rng = np.random.default_rng(seed)
    G, E = [np.eye(4)], [np.eye(4)]
    for _ in range(n - 1):
        step = pose(
            rot(np.array([0.002, 0.003, 0.03]) * rng.standard_normal(3)),
            (1.0 + 0.1 * rng.standard_normal(), 0.05 * rng.standard_normal(), 0.0),
        )
        noise = pose(rot(0.002 * rng.standard_normal(3)), 0.02 * rng.standard_normal(3))
        G.append(G[-1] @ step)
        E.append(E[-1] @ step @ noise)
    return np.array(G), np.array(E)


def stamps(n: int) -> np.ndarray:
    return T0_NS + np.arange(n, dtype=np.int64) * STEP_NS


# ---- metrics with known answers -----------------------------------------------------------------


def test_a_trajectory_against_itself_has_no_error():
    G = circle(400, 50.0)  # 314 m: KITTI segments of 100-300 m
    acc = ev.evaluate(stamps(400), G, stamps(400), G)
    assert acc["frames"] == 400 and acc["associated_by"] == "stamps"
    assert acc["path_m"] == pytest.approx(2 * np.pi * 50 * 399 / 400, rel=1e-3)
    for k in ("ape_m", "rpe_m", "rpe_deg"):
        assert set(acc[k]) == {"rmse", "mean", "median", "std", "min", "max"}
        assert max(acc[k].values()) < 1e-9, (k, acc[k])
    k = acc["kitti"]
    assert k["segments"] > 0 and k["translation_pct"] < 1e-9 and k["rotation_deg_per_100m"] < 1e-9
    assert [b["length_m"] for b in k["by_length"]] == [100.0, 200.0, 300.0]
    assert acc["ate_m"] == acc["ape_m"]["rmse"] and acc["drift_pct"] < 1e-9
    json.dumps(acc, allow_nan=False)  # JSON as it is


def test_a_world_offset_is_aligned_away_and_a_height_error_is_not():
    G = circle(200, 30.0)
    W = pose(rot([0.1, -0.2, 1.0]), (5.0, -3.0, 2.0))
    acc = ev.evaluate(None, W @ G, None, G)
    assert acc["associated_by"] == "index"
    assert (
        acc["ape_m"]["max"] < 1e-9 and acc["rpe_m"]["max"] < 1e-9 and acc["rpe_deg"]["max"] < 1e-9
    )
    # every other pose 5 cm high, the rest 5 cm low: no rigid motion removes that (the circle's
    # cross-covariance with the alternating offsets is zero), so APE is 5 cm everywhere
    E = G.copy()
    E[:, 2, 3] += 0.05 * (-1.0) ** np.arange(200)
    acc = ev.evaluate(None, E, None, G)
    a = acc["ape_m"]
    assert a["rmse"] == pytest.approx(0.05, abs=1e-9) and a["std"] < 1e-9
    assert a["min"] == pytest.approx(0.05, abs=1e-9) and a["max"] == pytest.approx(0.05, abs=1e-9)
    # consecutive poses 10 cm apart in height, no rotation error
    assert acc["rpe_m"]["mean"] == pytest.approx(0.1, abs=1e-9) and acc["rpe_deg"]["max"] < 1e-9


def test_a_rotation_error_per_step_is_the_rpe_angle():
    # truth turning 1 deg per 1 m step; the estimate turns 0.01 deg more about its own origin each
    # step: every relative rotation is 0.01 deg off, and the k-th step's translation, seen in a
    # frame k * 0.01 deg rotated, is 2 |t| sin(k eps / 2) off
    n, eps = 300, np.radians(0.01)
    G, E = [np.eye(4)], [np.eye(4)]
    for k in range(1, n):
        G.append(G[-1] @ pose(rot_z(np.radians(1.0)), (1.0, 0, 0)))
        E.append(G[-1] @ pose(rot_z(k * eps)))
    acc = ev.evaluate(stamps(n), np.array(E), stamps(n), np.array(G))
    r = acc["rpe_deg"]
    assert r["min"] == pytest.approx(0.01, rel=1e-6) and r["max"] == pytest.approx(0.01, rel=1e-6)
    want = 2 * 1.0 * np.sin(np.arange(n - 1) * eps / 2)
    assert acc["rpe_m"]["max"] == pytest.approx(want.max(), rel=1e-6)
    assert acc["rpe_m"]["mean"] == pytest.approx(want.mean(), rel=1e-6)
    assert acc["rpe_m"]["rmse"] == pytest.approx(np.sqrt(np.mean(want**2)), rel=1e-6)


def test_kitti_translation_error_of_a_one_percent_scale_error():
    # 1000 m straight, one pose per metre, the estimate 1 % long. A segment of L m ends at the
    # first frame *beyond* L (the devkit's lastFrameFromSegmentLength), L + 1 m away: its error is
    # 1 % of L + 1 m, divided by L
    n = 1001
    G = straight(n, 1.0)
    E = G.copy()
    E[:, 0, 3] *= 1.01
    acc = ev.evaluate(None, E, None, G)
    errs = [
        0.01 * (L + 1) / L for f in range(0, n, 10) for L in range(100, 900, 100) if f + L + 1 < n
    ]
    k = acc["kitti"]
    assert k["segments"] == len(errs)
    assert k["translation_pct"] == pytest.approx(100 * np.mean(errs), rel=1e-9)
    assert k["rotation_deg_per_100m"] == 0.0 and k["rotation_deg_per_m"] == 0.0
    by = {b["length_m"]: b for b in k["by_length"]}
    assert by[100.0]["translation_pct"] == pytest.approx(1.01, rel=1e-9)
    assert acc["rpe_m"]["mean"] == pytest.approx(0.01, rel=1e-9)  # 1 cm of each 1 m step
    # on a 1000 m circle the chord between a segment's ends, not its arc, is 1 % off
    n, r = 2000, 1000 / (2 * np.pi)
    G = circle(n, r)
    E = G.copy()
    E[:, :3, 3] *= 1.01
    k = ev.evaluate(None, E, None, G)["kitti"]
    arc = 2 * r * np.sin(np.pi / n) * np.arange(n)  # the path along the poses' chords
    errs = []
    for f in range(0, n, 10):
        for L in range(100, 900, 100):
            last = next((i for i in range(f, n) if arc[i] > arc[f] + L), None)
            if last is not None:
                errs.append(0.01 * 2 * r * np.sin((last - f) * np.pi / n) / L)
    assert k["segments"] == len(errs)
    assert k["translation_pct"] == pytest.approx(100 * np.mean(errs), rel=1e-6)
    assert k["rotation_deg_per_100m"] < 1e-9


def test_kitti_metrics_need_a_100_m_segment():
    G = straight(50, 1.0)  # 49 m
    acc = ev.evaluate(None, G, None, G)
    assert acc["kitti"] is None and "49.0 m" in acc["kitti_note"]
    assert acc["drift_segment_m"] == pytest.approx(24.5)


def test_kitti_agrees_with_kiss_icps_devkit_port():
    # KISS-ICP's metrics are the devkit's C++ (float results); it prints rotation in deg/m,
    # converting with 180 / 3.14
    metrics = pytest.importorskip("kiss_icp.metrics")
    G, E = random_walk(1200, seed=21)
    k = ev.evaluate(None, E, None, G)["kitti"]
    t_pct, r_deg_m = metrics.sequence_error(G, E)
    assert k["translation_pct"] == pytest.approx(t_pct, rel=1e-5)
    assert k["rotation_deg_per_m"] * np.pi / 3.14 == pytest.approx(r_deg_m, rel=1e-5)
    _, ate_m = metrics.absolute_trajectory_error(G, E)
    assert ev.evaluate(None, E, None, G)["ape_m"]["rmse"] == pytest.approx(ate_m, rel=1e-5)


# ---- files --------------------------------------------------------------------------------------


def write_kitti(path, poses):
    path.write_text("".join(" ".join(f"{v:.12e}" for v in T[:3, :4].ravel()) + "\n" for T in poses))


def test_kitti_camera_poses_through_calib_become_lidar_poses(tmp_path):
    G_lidar, _ = random_walk(40, seed=3)
    Tr = pose(rot([1.2, -1.2, 1.2]), (-0.004, -0.076, -0.27))  # LiDAR -> camera, KITTI-like
    write_kitti(tmp_path / "00.txt", Tr @ G_lidar @ np.linalg.inv(Tr))
    row = " ".join(f"{v:.12e}" for v in Tr[:3, :4].ravel())
    P0 = "P0: 7.188560000000e+02 0 6.071928000000e+02 0 0 7.188560000000e+02 1.852157e+02 0 0 0 1 0"
    calibs = {
        "calib.txt": f"{P0}\nP1: {P0[4:]}\nTr: {row}\n",
        "velo_to_cam.txt": f"Tr_velo_to_cam: {row}\n",
        "raw.txt": "calib_time: 15-Mar-2012 11:37:16\nR: "
        + " ".join(f"{v:.12e}" for v in Tr[:3, :3].ravel())
        + "\nT: "
        + " ".join(f"{v:.12e}" for v in Tr[:3, 3])
        + "\n",
    }
    for name, text in calibs.items():
        (tmp_path / name).write_text(text)
        assert np.abs(ev.read_kitti_calib(tmp_path / name) - Tr).max() < 1e-11, name
        st, P = ev.load_ground_truth(tmp_path / "00.txt", tmp_path / name)
        assert st is None and np.abs(P - G_lidar).max() < 1e-9, name
    # without the calibration the poses are the camera's, and differ
    st, P = ev.load_ground_truth(tmp_path / "00.txt")
    assert np.abs(P - G_lidar).max() > 0.1
    (tmp_path / "nocal.txt").write_text(f"{P0}\n")
    with pytest.raises(ValueError, match=r"nocal.txt: no 'Tr:' line.*keys seen: P0"):
        ev.read_kitti_calib(tmp_path / "nocal.txt")
    (tmp_path / "short.txt").write_text(f"{P0}\nTr: 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"short.txt:2: Tr has 12 numbers"):
        ev.read_kitti_calib(tmp_path / "short.txt")
    ev.write_trajectory(tmp_path / "gt.tum", stamps(40), G_lidar, "tum")
    with pytest.raises(ValueError, match="is TUM"):
        ev.load_ground_truth(tmp_path / "gt.tum", tmp_path / "calib.txt")
    with pytest.raises(ValueError, match="--ground-truth"):
        ev.load_ground_truth(None, tmp_path / "calib.txt")
    assert ev.load_ground_truth(None) is None


def test_read_trajectory_tells_tum_from_kitti(tmp_path):
    G, _ = random_walk(5, seed=1)
    st = stamps(5)
    ev.write_trajectory(tmp_path / "a.tum", st, G, "tum")
    ev.write_trajectory(tmp_path / "a.kitti", st, G, "kitti")
    s, P = ev.read_trajectory(tmp_path / "a.tum")
    assert (s == st).all() and np.abs(P - G).max() < 1e-8  # 9 decimals: the ns stamps exactly
    s, P = ev.read_trajectory(tmp_path / "a.kitti")
    assert s is None and np.abs(P - G).max() < 1e-8
    s, _ = ev.read_trajectory(tmp_path / "a.kitti", stamps_ns=st)
    assert (s == st).all()
    with pytest.raises(ValueError, match="5 poses but 4 stamps"):
        ev.read_trajectory(tmp_path / "a.kitti", stamps_ns=st[:4])
    with pytest.raises(ValueError, match="its own stamps"):
        ev.read_trajectory(tmp_path / "a.tum", stamps_ns=st)
    bad = {
        "cols.txt": ("# a comment\n1 2 3 4 5 6\n", r"cols.txt:2: 6 columns: neither TUM"),
        "empty.txt": ("# nothing\n\n", "empty.txt: no pose"),
        "word.tum": ("0.1 1 2 3 0 0 0 1\n0.2 1 x 3 0 0 0 1\n", r"word.tum:2: .*not a number"),
        "stamp.tum": ("abc 1 2 3 0 0 0 1\n", r"stamp.tum:1: the stamp 'abc'"),
        "quat.tum": ("0.1 1 2 3 0 0 0 0\n", r"quat.tum:1: the quaternion is zero"),
        "inf.kitti": ("1 0 0 inf 0 1 0 0 0 0 1 0\n", r"inf.kitti:1: .*not finite"),
        "rot.kitti": (
            "1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 0 0 1 0 0 0 0 1 0\n",
            r"rot.kitti:2: the 3 x 3 part is not a rotation",
        ),
        "mixed.kitti": (
            "1 0 0 0 0 1 0 0 0 0 1 0\n0.1 1 2 3 0 0 0 1\n",
            r"mixed.kitti:2: a KITTI pose line has 12 numbers, this has 8",
        ),
    }
    for name, (text, match) in bad.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ValueError, match=match):
            ev.read_trajectory(tmp_path / name)
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00\x01" * 10)
    with pytest.raises(ValueError, match="not a text file"):
        ev.read_trajectory(tmp_path / "bin.txt")
    # seconds in exponent notation, as some tools write them
    (tmp_path / "exp.tum").write_text("1.5e1 1 2 3 0 0 0 1\n")
    assert ev.read_tum(tmp_path / "exp.tum")[0][0] == 15 * 10**9


def test_association_by_stamps_else_by_index(tmp_path):
    G = straight(10, 1.0)
    # stamps on both sides: the ground truth at 5 Hz pairs with every other 10 Hz frame
    acc = ev.evaluate(stamps(10), G, stamps(10)[::2], G[::2])
    assert acc["associated_by"] == "stamps" and acc["frames"] == 5
    # KITTI ground truth (no stamps): line i is frame i
    ei, gi, by = ev.associate_poses(stamps(10), 10, None, 10)
    assert by == "index" and (ei == np.arange(10)).all() and (gi == ei).all()
    with pytest.raises(ValueError, match="needs equal counts: 10 estimated poses, 9 ground-truth"):
        ev.evaluate(stamps(10), G, None, G[:9])
    with pytest.raises(ValueError, match=r"0 of 10 estimated poses .* within 20 ms"):
        ev.evaluate(stamps(10), G, stamps(10) + 10**12, G)
    with pytest.raises(ValueError, match="go back in time at pose 5"):
        ev.evaluate(stamps(10), G, stamps(10)[[0, 1, 2, 3, 5, 4, 6, 7, 8, 9]], G)
    with pytest.raises(ValueError, match="at least 2"):
        ev.evaluate(None, G[:1], None, G[:1])


# ---- results folder -----------------------------------------------------------------------------


def test_results_folder_reads_back(tmp_path):
    G, E = random_walk(30, seed=7)
    st = stamps(30)
    config = {
        "engine": "exact",
        "voxel_m": 1.0,
        "deskew": True,
        "cache_bytes": None,
        "note": 'a "quoted": value',
        "bad": float("nan"),
    }
    summary = {"frames": 30, "accuracy": ev.evaluate(st, E, st, G), "nan": float("nan")}
    files = ev.write_results(tmp_path / "out", "drive", st, E, config, summary, gt=(st, G))
    names = sorted(p.rsplit("/", 1)[1] for p in files)
    assert names == sorted(
        f"drive_{s}"
        for s in (
            "poses_tum.txt",
            "poses_kitti.txt",
            "poses.npy",
            "stamps.txt",
            "config.yaml",
            "summary.json",
            "gt_poses_tum.txt",
            "gt_poses_kitti.txt",
        )
    )
    d = tmp_path / "out"
    s, P = ev.read_trajectory(d / "drive_poses_tum.txt")
    assert (s == st).all() and np.abs(P - E).max() < 1e-8
    s, P = ev.read_trajectory(d / "drive_poses_kitti.txt")
    assert s is None and np.abs(P - E).max() < 1e-8
    assert (np.load(d / "drive_poses.npy") == E).all()
    lines = (d / "drive_stamps.txt").read_text().splitlines()
    assert lines[0] == "1700000000.123456789" and len(lines) == 30
    assert [int(x.replace(".", "")) for x in lines] == st.tolist()
    s, P = ev.read_trajectory(d / "drive_gt_poses_tum.txt")
    assert (s == st).all() and np.abs(P - G).max() < 1e-8
    assert (d / "drive_config.yaml").read_text().splitlines() == [
        'engine: "exact"',
        "voxel_m: 1.0",
        "deskew: true",
        "cache_bytes: null",
        'note: "a \\"quoted\\": value"',
        "bad: .nan",
    ]
    back = json.loads((d / "drive_summary.json").read_text())
    assert back["nan"] is None and back["accuracy"]["ape_m"] == summary["accuracy"]["ape_m"]


def test_results_name():
    assert ev.results_name("drive.pcap") == "drive"
    assert ev.results_name("/data/kitti/sequences/00/velodyne/") == "00"
    assert ev.results_name("rosbag2_x/") == "rosbag2_x"
    assert ev.results_name("udp://0.0.0.0:6699") == "udp_0.0.0.0_6699"


# ---- the CLI ------------------------------------------------------------------------------------


def test_cli_kitti_ground_truth_with_calib_and_results(tmp_path, capsys):
    from lidarnn.cli import main
    from lidarnn.sim import simulate

    pcap, tum = tmp_path / "drive.pcap", tmp_path / "gt.tum"
    simulate(pcap, frames=6, speed_mps=10.0, yaw_rate_dps=10.0, seed=5, tum_path=tum)
    traj = tmp_path / "t.tum"
    assert main(["odometry", str(pcap), "-o", str(traj), "--ground-truth", str(tum), "--json"]) == 0
    by_tum = json.loads(capsys.readouterr().out)["accuracy"]
    # the same truth as KITTI camera poses, one line per frame, and its calib.txt
    run_st, _ = ev.read_tum(traj)
    gst, gP = ev.read_tum(tum)
    _, gi = ev.associate(run_st, gst)
    Tr = pose(rot([1.2, -1.2, 1.2]), (0.0, -0.08, -0.27))
    write_kitti(tmp_path / "gt.kitti", Tr @ gP[gi] @ np.linalg.inv(Tr))
    (tmp_path / "calib.txt").write_text("Tr: " + " ".join(f"{v:.12e}" for v in Tr[:3, :4].ravel()))
    out = tmp_path / "res"
    assert (
        main(
            [
                "odometry",
                str(pcap),
                "-o",
                str(traj),
                "--ground-truth",
                str(tmp_path / "gt.kitti"),
                "--calib",
                str(tmp_path / "calib.txt"),
                "--results",
                str(out),
                "--json",
            ]
        )
        == 0
    )
    s = json.loads(capsys.readouterr().out)
    acc = s["accuracy"]
    assert acc["associated_by"] == "index" and acc["frames"] == by_tum["frames"]
    assert acc["ape_m"]["rmse"] == pytest.approx(by_tum["ape_m"]["rmse"], abs=1e-7)
    assert acc["rpe_deg"]["mean"] == pytest.approx(by_tum["rpe_deg"]["mean"], abs=1e-7)
    assert acc["kitti"] is None and "no segment of 100 m" in acc["kitti_note"]
    assert json.loads((out / "drive_summary.json").read_text())["accuracy"] == acc
    assert (out / "drive_gt_poses_kitti.txt").is_file() and s["results"] == str(out)
    # the text report
    assert main(["odometry", str(pcap), "-o", str(traj), "--ground-truth", str(tum)]) == 0
    text = capsys.readouterr().out
    assert "APE (aligned SE(3)): rmse" in text and "RPE per frame" in text and "KITTI: none" in text
    # --calib wants a KITTI ground truth; checked before the run
    assert (
        main(
            [
                "odometry",
                str(pcap),
                "-o",
                str(traj),
                "--ground-truth",
                str(tum),
                "--calib",
                str(tmp_path / "calib.txt"),
            ]
        )
        == 2
    )
    assert "is TUM" in capsys.readouterr().err
