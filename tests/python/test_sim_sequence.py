"""Simulated point-cloud sequences (lidarnn.sim.simulate_sequence / simulate_clouds, `lidarnn
simulate --format kitti|pcd`): the KITTI and PCD layouts, point orders, fields, and points that
land on the scene when moved by the exact pose at their own firing time."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import lidarnn
from lidarnn import formats, sim
from lidarnn.evaluation import read_tum

# A moving, turning, swaying sensor: every frame is skewed, and the sway makes the skew show in z.
DRIVE = dict(speed_mps=12.0, yaw_rate_dps=25.0, wobble_deg=2.0, seed=7)


def _azimuth(xyz):
    return np.arctan2(xyz[:, 1], xyz[:, 0])


def _elevation_deg(xyz):
    return np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))


def _world(xyz, T):
    """Points (N, 3) moved by per-point poses (N, 4, 4)."""
    return np.einsum("nij,nj->ni", T[:, :3, :3], xyz.astype(np.float64)) + T[:, :3, 3]


@pytest.fixture(scope="module")
def kitti(tmp_path_factory):
    d = tmp_path_factory.mktemp("kitti")
    r = sim.simulate_sequence(
        d, format="kitti", beams="hdl64", frames=3, columns=600, first_frame=5, **DRIVE
    )  # the first scan's pose is not identity
    return d, r


@pytest.fixture(scope="module")
def pcd(tmp_path_factory):
    d = tmp_path_factory.mktemp("pcd")
    r = sim.simulate_sequence(d, format="pcd", beams="vlp16", frames=2, **DRIVE)
    return d, r


def test_kitti_layout_and_counts(kitti):
    d, r = kitti
    bins = sorted((d / "velodyne").glob("*.bin"))
    assert [b.name for b in bins] == ["000000.bin", "000001.bin", "000002.bin"]
    clouds = [formats.read_kitti_bin(b) for b in bins]
    assert r["frames"] == 3 and r["lasers"] == 64 and r["columns"] == 600
    assert r["points"] == sum(len(c) for c in clouds) > 3 * 64 * 600 // 2
    for c in clouds:
        assert 0 <= c[:, 3].min() and c[:, 3].max() <= 1 and c[:, 3].max() > 0.3  # reflectance
    assert len(np.loadtxt(d / "times.txt")) == len(np.loadtxt(d / "poses.txt")) == 3


def test_kitti_points_are_in_laser_order(kitti):
    """Laser after laser, each sweep once round from the back: atan2 falls within a laser and
    jumps up once per new laser; the lasers come by id, not by elevation (HDL-64E ids are
    interleaved)."""
    d, r = kitti
    table = sim.simulate_clouds(beams="hdl64", frames=1, columns=8)["vertical_deg"]
    for b in sorted((d / "velodyne").glob("*.bin")):
        xyz = formats.read_kitti_bin(b)[:, :3]
        jumps = np.flatnonzero(np.diff(_azimuth(xyz)) > np.pi) + 1
        assert len(jumps) == 63
        assert _azimuth(xyz[:1])[0] > np.pi - 2 * np.pi / 600  # starts just past the back
        groups = np.split(_elevation_deg(xyz), jumps)
        assert np.allclose([np.median(g) for g in groups], table, atol=1e-3)
    assert not np.all(np.diff(table[:32]) < 0)


def test_elevation_order_puts_the_highest_beam_first(tmp_path):
    r = sim.simulate_sequence(
        tmp_path, format="kitti", beams="hdl64", frames=1, columns=300, order="elevation"
    )
    assert r["order"] == "elevation"
    xyz = formats.read_kitti_bin(tmp_path / "velodyne" / "000000.bin")[:, :3]
    groups = np.split(_elevation_deg(xyz), np.flatnonzero(np.diff(_azimuth(xyz)) > np.pi) + 1)
    medians = [np.median(g) for g in groups]
    assert len(medians) == 64 and np.all(np.diff(medians) < 0)


def test_kitti_poses_times_and_tum_agree(kitti):
    d, r = kitti
    stamps_ns, T_tum = read_tum(d / "poses_tum.txt")
    assert np.array_equal(stamps_ns, r["stamps_ns"])
    assert np.all(np.diff(stamps_ns) == 100_000_000)  # 600 rpm, a frame per revolution
    rows = np.loadtxt(d / "poses.txt").reshape(-1, 3, 4)
    assert not np.allclose(T_tum[0][:3, :3], np.eye(3), atol=1e-3)  # so R0 matters below
    rel = np.linalg.inv(T_tum[0]) @ T_tum
    assert np.allclose(rows, rel[:, :3, :], atol=2e-8)
    assert np.allclose(rows[0], np.eye(4)[:3])  # the world is the first scan
    assert np.allclose(np.loadtxt(d / "times.txt"), (stamps_ns - stamps_ns[0]) * 1e-9, atol=1e-9)
    # the sensor really moved: 12 m/s for 0.2 s, turning 25 deg/s
    assert np.linalg.norm(rows[2, :, 3]) == pytest.approx(2.4, abs=0.01)
    assert np.degrees(np.arctan2(rows[2, 1, 0], rows[2, 0, 0])) == pytest.approx(5.0, abs=0.05)


def test_pcd_fields_order_and_names(pcd):
    d, r = pcd
    files = sorted(d.glob("*.pcd"))
    stamps_ns, _ = read_tum(d / "poses_tum.txt")
    assert [f.name for f in files] == [f"{s}.pcd" for s in stamps_ns]
    header = files[0].read_bytes()[:400].decode("ascii", "replace")
    assert "FIELDS x y z intensity ring time\n" in header
    assert "TYPE F F F F U F\n" in header and "SIZE 4 4 4 4 2 4\n" in header
    total = 0
    for f in files:
        c = formats.read_pcd(f)
        total += len(c["x"])
        t = c["time"]
        assert t.dtype == np.float32 and t.min() >= 0 and t.max() < 0.1
        assert np.all(np.diff(t) >= 0)  # firing order: the VLP-16 fires one laser at a time
        assert c["ring"].dtype == np.uint16 and set(np.unique(c["ring"])) == set(range(16))
        # ring = elevation rank (velodyne_pointcloud): ring 0 is the -15 deg beam
        xyz = np.column_stack([c["x"], c["y"], c["z"]])
        assert np.median(_elevation_deg(xyz[c["ring"] == 0])) == pytest.approx(-15, abs=1e-3)
        assert np.median(_elevation_deg(xyz[c["ring"] == 15])) == pytest.approx(15, abs=1e-3)
    assert total == r["points"]


@pytest.mark.parametrize(
    "ring_field,time_field,fields",
    [
        (False, True, ["x", "y", "z", "intensity", "time"]),
        (True, False, ["x", "y", "z", "intensity", "ring"]),
        (False, False, ["x", "y", "z", "intensity"]),
    ],
)
def test_pcd_ring_and_time_fields_can_be_left_out(tmp_path, ring_field, time_field, fields):
    sim.simulate_sequence(
        tmp_path,
        format="pcd",
        beams="vlp16",
        frames=1,
        columns=360,
        ring_field=ring_field,
        time_field=time_field,
    )
    (f,) = tmp_path.glob("*.pcd")
    assert list(formats.read_pcd(f)) == fields


def test_pcd_points_land_on_the_ground_at_their_own_firing_time(pcd):
    """Moved by the pose at stamp + time, nothing lies below the ground and much lies on it;
    moved by the frame's pose instead, the swaying sensor's points miss by centimetres."""
    d, _ = pcd
    stamps_ns, T_frame = read_tum(d / "poses_tum.txt")
    for stamp, T0 in zip(stamps_ns, T_frame):
        c = formats.read_pcd(d / f"{stamp}.pcd")
        xyz = np.column_stack([c["x"], c["y"], c["z"]])
        t_ns = stamp + np.round(c["time"].astype(np.float64) * 1e9).astype(np.int64)
        z = _world(xyz, sim.poses_at(t_ns, **DRIVE))[:, 2]
        assert z.min() > -1e-4
        assert np.mean(np.abs(z) < 1e-4) > 0.15  # the 8 downward VLP-16 beams mostly see ground
        z_frame_pose = (xyz @ T0[:3, :3].T + T0[:3, 3])[:, 2]
        assert np.mean(z_frame_pose < -0.02) > 0.05


def test_clouds_in_memory(tmp_path):
    r = sim.simulate_clouds(
        beams="os128", frames=2, columns=256, scene="room", speed_mps=1.0, noise_m=0.01, seed=3
    )
    assert r["beams"] == "os128" and r["columns"] == 256 and len(r["vertical_deg"]) == 128
    f = r["frames"][1]
    n = len(f["stamp_ns"])
    assert n > 0.9 * 128 * 256  # a closed room
    assert f["xyz"].shape == (n, 3) and f["xyz"].dtype == np.float32
    for k, dt in [
        ("intensity", np.uint8),
        ("ring", np.uint16),
        ("laser", np.uint16),
        ("column", np.uint32),
        ("stamp_ns", np.int64),
    ]:
        assert f[k].shape == (n,) and f[k].dtype == dt
    assert f["start_ns"] == f["stamp_ns"].min() and f["end_ns"] == f["stamp_ns"].max()
    assert np.allclose(
        f["T_world_sensor_end"], sim.poses_at([f["end_ns"]], scene="room", speed_mps=1.0)[0]
    )
    assert np.array_equal(r["ring_of_laser"][f["laser"]], f["ring"])
    again = sim.simulate_clouds(
        beams="os128",
        frames=2,
        columns=256,
        scene="room",
        speed_mps=1.0,
        noise_m=0.01,
        seed=3,
        threads=1,
    )
    assert np.array_equal(again["frames"][1]["xyz"], f["xyz"])


def test_custom_beam_list_and_firing_offsets():
    r = sim.simulate_clouds(
        beams=sim.uniform_beams(8),
        columns=100,
        frames=1,
        firing_offset_ns=[1000 * i for i in range(8)],
        order="laser",
    )
    assert np.allclose(r["vertical_deg"], np.linspace(-15, 15, 8)) and r["beams"] == "custom"
    f = r["frames"][0]
    assert np.array_equal(f["laser"], f["ring"])  # ascending elevations: ids are ranks
    column_ns = f["stamp_ns"] - f["start_ns"] - 1000 * f["laser"].astype(np.int64)
    assert np.allclose(column_ns, f["column"] * 1e6, atol=1)  # 100 columns per 100 ms
    assert sim.uniform_beams(1) == [0.0]


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(format="las"), "format"),
        (dict(beams="hdl65"), "hdl65"),
        (dict(beams=[-10, 95]), r"vertical_deg\[1\]"),
        (dict(beams=["a"]), r"beams\[0\]"),
        (dict(columns=0), "columns"),
        (dict(columns=2.5), "columns"),
        (dict(frames=0), "frames"),
        (dict(order="random"), "order"),
        (dict(ring_field="yes"), "ring_field"),
        (dict(rpm=10), "rpm"),
        (dict(noise_m=-0.1), "noise_m"),
        (dict(scene="moon"), "moon"),
        (dict(beams="vlp16", columns=4000), "firing_offset_ns"),  # laser 15 past a 25 us column
        (dict(min_range_m=5, max_range_m=1), "range"),
        (dict(beams=[0, 1], vertical_deg=[0, 1]), "not both"),
        (dict(bogus=1), "bogus"),
    ],
)
def test_bad_options_are_errors(tmp_path, kwargs, match):
    with pytest.raises(lidarnn.Error, match=match):
        sim.simulate_sequence(tmp_path / "out", **{"frames": 1, **kwargs})


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "lidarnn", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_kitti_and_pcd(tmp_path):
    r = run(
        "simulate",
        "--format",
        "kitti",
        "-o",
        tmp_path / "k",
        "--beams",
        "8",
        "--columns",
        "360",
        "--frames",
        "2",
        "--speed-mps",
        "3",
        "--tum",
        tmp_path / "gt.tum",
    )
    assert r.returncode == 0, r.stderr
    assert len(list((tmp_path / "k" / "velodyne").glob("*.bin"))) == 2
    assert (tmp_path / "gt.tum").read_text() == (tmp_path / "k" / "poses_tum.txt").read_text()
    assert "8 lasers x 360 columns" in r.stderr
    r = run(
        "simulate",
        "--format",
        "pcd",
        "-o",
        tmp_path / "p",
        "--beams",
        "vlp16",
        "--columns",
        "360",
        "--frames",
        "1",
        "--no-ring-field",
        "--no-time-field",
    )
    assert r.returncode == 0, r.stderr
    (f,) = (tmp_path / "p").glob("*.pcd")
    assert list(formats.read_pcd(f)) == ["x", "y", "z", "intensity"]


@pytest.mark.parametrize(
    "args,match",
    [
        (["-o", "x.pcap", "--beams", "hdl64"], "--beams: only for --format kitti or pcd"),
        (["--format", "kitti", "-o", "k", "--no-ring-field"], "only for --format pcd"),
        (["--format", "pcd", "-o", "p", "--dual"], "--dual"),
        (["--format", "pcd", "-o", "p", "--beams", "hdl65"], "--beams must be one of"),
        (["--format", "pcd", "-o", "p", "--beams", "0"], "beams must be in 1..1024"),
    ],
)
def test_cli_rejects_options_of_the_other_format(tmp_path, args, match):
    r = run("simulate", *[str(tmp_path / a) if a in ("x.pcap", "k", "p") else a for a in args])
    assert r.returncode == 2 and match in r.stderr
