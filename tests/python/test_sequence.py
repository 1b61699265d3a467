"""Point-cloud sequences (lidarnn.sequence): folders, globs and PointCloud2 bags as organized
frames on one grid, stamps, counted losses, bad input, and odometry on them against the
simulator's exact poses."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lidarnn
from lidarnn import cli, evaluation, formats, pipeline, sequence
from lidarnn.sim import simulate

from conftest import real_file as data_file  # skip locally, fail under CI


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A simulated RS-16 drive: its complete frames and the exact poses."""
    d = tmp_path_factory.mktemp("seq")
    simulate(d / "d.pcap", frames=7, speed_mps=6.0, yaw_rate_dps=15.0, seed=4, tum_path=d / "d.tum")
    frames = [f for f in lidarnn.open(d / "d.pcap") if f.meta.get("complete")]
    return d, frames, evaluation.read_tum(d / "d.tum")


def _laser_order(f):
    """A frame's points as a KITTI scan stores them: laser after laser, each from the back."""
    cols = np.roll(np.arange(f.columns), -f.columns // 2)
    xyz, inten = [], []
    for r in range(f.rings):
        v = f.valid[r, cols]
        xyz.append(f.xyz[r, cols][v])
        inten.append(f.intensity[r, cols][v] / np.float32(255))
    return np.concatenate(xyz), np.concatenate(inten)


def _firing_order(f):
    """Column after column, as the ROS velodyne driver publishes."""
    v = f.valid.T
    return f.xyz.transpose(1, 0, 2)[v], f.intensity.T[v]


def _kitti_folder(path, frames):
    (path / "velodyne").mkdir(parents=True)
    t0 = frames[0].meta["stamp_ns"]
    with open(path / "times.txt", "w") as fh:
        for i, f in enumerate(frames):
            formats.write_kitti_bin(path / "velodyne" / f"{i:06d}.bin", *_laser_order(f))
            fh.write(f"{(f.meta['stamp_ns'] - t0) * 1e-9:.6e}\n")
    (path / "velodyne" / "LICENSE").write_text("not a scan\n")
    return t0


def _ate(run, truth):
    acc = evaluation.evaluate(run.stamps_ns, run.poses, *truth)
    return acc["ape_m"]["rmse"]


def test_decoded_pcd_folder_round_trips_to_the_same_grids(tmp_path, drive):
    _, frames, _ = drive
    for f in frames:
        formats.write_frame(tmp_path / f"{f.meta['stamp_ns']}.pcd", f)
    s = lidarnn.open(tmp_path)
    out = list(s)
    assert len(out) == len(frames) and s.info()["ring_source"] == "field"
    for a, b in zip(out, frames):
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_array_equal(a.xyz[a.valid], b.xyz[b.valid])
        # times are float32 seconds after the frame's start (what PCD readers expect): within
        # 10 ns of the decoded ones, far below the sensors' microsecond clocks
        d = a.stamp_ns[a.valid] - b.stamp_ns[b.valid]
        assert np.abs(d).max() <= 10, np.abs(d).max()
        assert a.meta["stamp_ns"] == int(a.stamp_ns[a.valid].min())  # names are stamps too
    assert s.stats()["points_dropped"] == 0 and s.info()["stamp_source"] == "file names"
    # named otherwise (decode's frame_000001.pcd), the grid comment's start_ns is the stamp
    (tmp_path / "named").mkdir()
    for f in frames:
        formats.write_frame(tmp_path / "named" / f"frame_{f.index:06d}.pcd", f)
    s = lidarnn.open(tmp_path / "named")
    assert [x.start_ns for x in s] == [f.start_ns for f in frames]
    assert s.info()["stamp_source"] == "lidarnn grid comment"
    # organize() of one of them: exactly the grid its ring and column fields describe
    for fmt in ("pcd", "ply"):
        formats.write_frame(tmp_path / f"one.{fmt}", frames[2])
        g = lidarnn.organize(tmp_path / f"one.{fmt}")
        assert g.shape == frames[2].shape
        np.testing.assert_array_equal(g.valid, frames[2].valid)


def test_kitti_folder_rings_from_the_laser_order(tmp_path, drive):
    _, frames, truth = drive
    t0 = _kitti_folder(tmp_path / "00", frames)
    s = lidarnn.open(tmp_path / "00")
    out = list(s)
    inf, st = s.info(), s.stats()
    assert inf["ring_source"] == "order" and inf["rings"] == 16
    # each row at its points' median elevation: near the laser's (the lens offset tilts near
    # points' elevations by up to a tenth of a degree)
    np.testing.assert_allclose(inf["vertical_deg"], np.sort(frames[0].vertical_deg), atol=0.1)
    assert st["ignored_files"] == 1 and inf["stamp_source"] == "times.txt"
    kept = st["points"] / (st["points_in"] - st["points_invalid"])
    assert kept >= 0.99, kept
    np.testing.assert_allclose(
        [f.meta["stamp_ns"] for f in out],  # times.txt: 7 digits
        [f.meta["stamp_ns"] - t0 for f in frames],
        atol=1e3,
    )
    # per-point times from the azimuth (the scan carries none), within the frame period
    f = out[1]
    span = f.stamp_ns[f.valid].max() - f.stamp_ns[f.valid].min()
    assert f.meta["time_source"] == "azimuth" and 0.9e8 < span <= 1.01e8
    # odometry: the stamps are times.txt's, relative; compare motion with the truth
    run = pipeline.run(tmp_path / "00")
    assert not run.flag_counts()
    err = _ate(run, (truth[0] - t0, truth[1]))  # times.txt counts from the first scan
    assert err < 0.03, err


def test_firing_order_without_ring_field_estimates_the_angles(tmp_path, drive):
    _, frames, truth = drive
    for f in frames:
        xyz, inten = _firing_order(f)
        formats.write_pcd(tmp_path / f"{f.meta['stamp_ns']}.pcd", xyz, {"intensity": inten})
    s = lidarnn.open(str(tmp_path / "*.pcd"))  # a glob
    out = list(s)
    inf = s.info()
    assert inf["ring_source"] == "angles" and inf["rings"] == 16
    assert len({f.shape for f in out}) == 1  # one grid for the sequence
    st = s.stats()
    assert st["points"] >= 0.97 * (st["points_in"] - st["points_invalid"])
    run = pipeline.run(str(tmp_path / "*.pcd"))
    assert not run.flag_counts()
    assert _ate(run, truth) < 0.03


def test_clouds_without_rings_get_uniform_rows_and_still_move(tmp_path):
    """Three frames of a swaying drive merged into one cloud (as a deskewed map piece): its
    elevations show no rings; odometry runs on a grid of its own choosing, point to point, and
    follows the truth."""
    simulate(
        tmp_path / "m.pcap",
        frames=8,
        speed_mps=8.0,
        yaw_rate_dps=20.0,
        wobble_deg=2.0,
        seed=2,
        tum_path=tmp_path / "m.tum",
    )
    frames = [f for f in lidarnn.open(tmp_path / "m.pcap") if f.meta.get("complete")]
    truth = evaluation.read_tum(tmp_path / "m.tum")
    stamps = np.array([f.meta["stamp_ns"] for f in frames])
    ei, gi = evaluation.associate(stamps, truth[0])
    poses = truth[1][gi]
    seq = tmp_path / "merged"
    seq.mkdir()
    for i in range(2, len(frames)):
        parts = []
        for j in (i - 2, i - 1, i):
            T = np.linalg.inv(poses[i]) @ poses[j]
            parts.append(frames[j].points().astype(np.float64) @ T[:3, :3].T + T[:3, 3])
        formats.write_pcd(seq / f"{stamps[i]}.pcd", np.concatenate(parts).astype(np.float32))
    s = lidarnn.open(seq)
    list(s)
    assert s.info()["ring_source"] == "uniform" and "no rings" in s.info()["notes"][0]
    run = pipeline.run(seq)
    assert not run.flag_counts()
    moved = np.linalg.norm(run.poses[-1][:3, 3])
    assert moved > 3.0  # the sensor did not stand still
    assert _ate(run, truth) < 0.05


def test_odometry_of_organize_with_a_new_grid_per_frame_is_reprojected(drive):
    """The issue's case: organize() estimates a grid per cloud; Odometry re-projects."""
    _, frames, truth = drive
    odo = lidarnn.Odometry()
    shapes = set()
    for i, f in enumerate(frames):
        xyz, inten = _firing_order(f)
        # the estimate of another cloud may differ by a few columns: forced here
        g = lidarnn.organize(np.column_stack([xyz, inten]), columns=1795 + 2 * i)
        g.stamp_ns[g.valid] = f.meta["stamp_ns"]  # one stamp per frame
        g.start_ns = g.end_ns = f.start_ns
        shapes.add(g.shape)
        odo.register_frame(g)
    assert not any(not r.ok for r in odo.results), [r.flag for r in odo.results]
    assert len(shapes) > 1 and any(r.reprojected for r in odo.results)
    acc = evaluation.evaluate(odo.stamps_ns, odo.poses, *truth)
    assert acc["ape_m"]["rmse"] < 0.05


def test_stamps_from_names_times_and_point_fields(tmp_path):
    xyz = np.random.default_rng(3).normal(size=(50, 3)).astype(np.float32) * 10
    ns = tmp_path / "ns"
    ns.mkdir()
    for stamp in (1691031766781547066, 1691031766880833506):
        formats.write_pcd(ns / f"{stamp}.pcd", xyz)
    assert sequence.file_stamps_ns(sequence.list_scans(ns)[0])[0].tolist() == [
        1691031766781547066,
        1691031766880833506,
    ]
    idx = tmp_path / "idx"
    idx.mkdir()
    for i in range(3):
        np.save(idx / f"{i:06d}.npy", xyz)
    s = lidarnn.open(idx, period_s=0.05)
    assert [f.meta["stamp_ns"] for f in s] == [0, 50_000_000, 100_000_000]
    assert s.info()["stamp_source"] == "period"
    # absolute per-point times (rslidar_sdk / Hesai "timestamp", float64 s) give the stamp
    pt = tmp_path / "pt"
    pt.mkdir()
    times = 1.7e9 + 0.25 + np.linspace(0, 0.09, len(xyz))
    formats.write_pcd(pt / "a.pcd", xyz, {"timestamp": times})
    f = next(iter(lidarnn.open(pt)))
    assert abs(f.meta["stamp_ns"] - 1_700_000_000_250_000_000) < 1000
    # relative float times (velodyne "time") count from the file-name stamp
    rel = sequence.point_stamps_ns({"time": np.array([0.0, 0.5], np.float32)}, 10**18)
    assert rel.tolist() == [10**18, 10**18 + 500_000_000]
    rel = sequence.point_stamps_ns({"t": np.array([0, 7], np.uint32)}, 5)  # ouster-ros ns
    assert rel.tolist() == [5, 12]


def test_bad_input_is_counted_or_a_clear_error(tmp_path, drive):
    _, frames, _ = drive
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "README").write_text("x")
    with pytest.raises(lidarnn.Error, match="holds no point-cloud scan"):
        lidarnn.open(empty)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    formats.write_frame(mixed / "a.pcd", frames[0])
    formats.write_frame(mixed / "b.bin", frames[1])
    with pytest.raises(lidarnn.Error, match="mixes scan formats"):
        lidarnn.open(mixed)
    with pytest.raises(TypeError, match="packet captures"):
        lidarnn.open(empty.parent / "mixed" / "a.pcd", min_range_m=1.0)
    # a truncated PCD in the middle costs that scan; NaN rows are counted, the rest kept
    seq = tmp_path / "seq"
    seq.mkdir()
    for i, f in enumerate(frames[:4]):
        xyz, inten = _firing_order(f)
        if i == 3:
            xyz = xyz.copy()
            xyz[::10] = np.nan
        formats.write_pcd(seq / f"{f.meta['stamp_ns']}.pcd", xyz, {"intensity": inten})
    cut = seq / f"{frames[2].meta['stamp_ns']}.pcd"
    cut.write_bytes(cut.read_bytes()[:5000])
    s = lidarnn.open(seq)
    out = list(s)
    st = s.stats()
    assert len(out) == 3 and st["bad_clouds"] == 1 and "truncated" in s.problems[0]
    # a scan larger than a file may be (a sparse file: nothing is written) is refused unread
    huge = tmp_path / "huge"
    huge.mkdir()
    for i, f in enumerate(frames[:2]):
        formats.write_kitti_bin(huge / f"{i:06d}.bin", *_laser_order(f))
    with open(huge / "000002.bin", "wb") as fh:
        fh.truncate(formats.MAX_ARRAY_BYTES + 16)
    s = lidarnn.open(huge)
    assert len(list(s)) == 2 and s.stats()["bad_clouds"] == 1
    assert "MAX_ARRAY_BYTES" in s.problems[0]
    assert out[-1].meta["points_invalid"] == (len(_firing_order(frames[3])[0]) + 9) // 10
    assert np.isfinite(out[-1].xyz[out[-1].valid]).all()


def test_cli_info_and_odometry_on_a_folder(tmp_path, drive, capsys):
    _, frames, _ = drive
    _kitti_folder(tmp_path / "00", frames)
    assert cli.main(["info", str(tmp_path / "00"), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["rings"] == 16 and r["frames"] == len(frames) and r["points"] > 0
    assert r["points_dropped"] <= 0.01 * r["points"] and "columns" in r
    out = tmp_path / "traj.tum"
    assert (
        cli.main(
            [
                "odometry",
                str(tmp_path / "00"),
                "-o",
                str(out),
                "--json",
                "--results",
                str(tmp_path / "res"),
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["flagged"] == 0 and (tmp_path / "res" / "00_poses_kitti.txt").exists()
    assert summary["grid"]["rings"] == 16 and summary["grid"]["ring_source"] == "order"
    assert cli.main(["info", str(tmp_path / "00"), "--rings", "16", "--min-range-m", "1"]) == 2
    assert "--min-range-m: only for packet captures" in capsys.readouterr().err


def test_cli_fails_when_most_frames_are_flagged(tmp_path, drive, capsys):
    _, frames, _ = drive
    seq = tmp_path / "flagged"
    seq.mkdir()
    for i, f in enumerate(frames):
        xyz, inten = _firing_order(f)
        if i >= 2:  # a few points far away: nothing to match
            xyz = xyz[:30] + np.float32(5e3)
        formats.write_pcd(seq / f"{f.meta['stamp_ns']}.pcd", xyz, {"intensity": inten[: len(xyz)]})
    code = cli.main(["odometry", str(seq), "-o", str(tmp_path / "t.tum"), "--rings", "16"])
    err = capsys.readouterr().err
    assert code == 2 and "5 of 7 frames flagged" in err and "5 x " in err


def test_pointcloud2_bags_of_each_driver_layout(tmp_path, drive):
    """PointCloud2 bags (sqlite3 and MCAP, the four driver layouts) give the same grid as the
    folder of the same clouds, and register without a flag."""
    from lidarnn import pointcloud2

    _, frames, truth = drive
    clouds = []
    for f in frames:
        xyz, fields = formats.frame_to_fields(f)
        order = np.lexsort((fields["ring"], fields["column"]))  # firing order
        rel = (fields["stamp_ns"][order] - f.meta["stamp_ns"]) * 1e-9
        clouds.append(
            (
                f.meta["stamp_ns"],
                xyz[order],
                {
                    "intensity": fields["intensity"][order].astype(np.float32),
                    "ring": fields["ring"][order],
                    "time": rel.astype(np.float32),
                    "t": (rel * 1e9).astype(np.uint32),
                    "timestamp": f.meta["stamp_ns"] * 1e-9 + rel,
                },
            )
        )
    from test_pointcloud2 import _writes_mcap

    mcap = "mcap" if _writes_mcap() else "sqlite3"  # rosbags 0.10 (make test-min-deps) writes none
    shapes = set()
    for layout, storage in [
        ("velodyne", "sqlite3"),
        ("ouster", mcap),
        ("rslidar", "sqlite3"),
        ("hesai", mcap),
    ]:
        bag = tmp_path / f"{layout}_{storage}"
        names = {
            "velodyne": ("intensity", "ring", "time"),
            "ouster": ("intensity", "ring", "t"),
            "rslidar": ("intensity", "ring", "timestamp"),
            "hesai": ("intensity", "ring", "timestamp"),
        }[layout]
        pointcloud2.write_cloud_bag(
            bag,
            [(st, xyz, {k: v[k] for k in names}) for st, xyz, v in clouds],
            layout=layout,
            storage=storage,
        )
        s = lidarnn.open(bag)
        out = list(s)
        assert len(out) == len(frames) and s.info()["ring_source"] == "field", layout
        shapes.add(out[0].shape)
        st = s.stats()
        assert st["points"] >= 0.97 * (st["points_in"] - st["points_invalid"]), layout
        run = pipeline.run(bag)
        assert not run.flag_counts(), layout
        assert _ate(run, truth) < 0.03, layout
    assert len(shapes) == 1


def test_real_garage_pcd_folder_is_static():
    """The ROS velodyne driver's PCDs (x y z _ intensity ring _, padding fields "_"), static:
    every frame registered, the sensor within 3 cm, at least 97 % of the points placed."""
    folder = data_file("velodyne-hdl32-garage-pcd")
    s = lidarnn.open(folder)
    run = pipeline.run(s)
    st = s.stats()
    assert s.info()["ring_source"] == "field" and s.info()["rings"] == 32
    assert st["ignored_files"] == 1  # its LICENSE
    assert st["points"] >= 0.97 * st["points_in"]
    assert not run.flag_counts() and len(run.results) == 20
    assert np.linalg.norm(run.poses[:, :3, 3], axis=1).max() < 0.03


@pytest.mark.parametrize("beams", ["vlp16", "hdl32", "hdl64", "os128"])
def test_rings_of_simulated_16_to_128_beam_folders(tmp_path, beams):
    """Every layout finds all the lasers: the KITTI laser order, the elevations of a firing-order
    PCD without ring field, and a PCD's ring field; each keeps at least 97 % of the points."""
    from lidarnn.sim import simulate_sequence

    want = {"vlp16": 16, "hdl32": 32, "hdl64": 64, "os128": 128}[beams]
    cases = [
        ("kitti", {}, "order"),
        ("pcd", {"ring_field": False}, "angles"),
        ("pcd", {"ring_field": True}, "field"),
    ]
    for fmt, extra, source in cases:
        out = tmp_path / f"{fmt}_{source}"
        r = simulate_sequence(out, format=fmt, beams=beams, frames=2, seed=3, **extra)
        s = lidarnn.open(out / "velodyne" if fmt == "kitti" else out)
        frames = list(s)
        inf, st = s.info(), s.stats()
        assert (inf["ring_source"], inf["rings"]) == (source, want), (fmt, source)
        assert st["points"] >= 0.97 * r["points"], (fmt, source, st)
        assert len({f.shape for f in frames}) == 1


def test_odometry_of_a_simulated_64_beam_kitti_folder(tmp_path):
    """A short HDL-64E-like drive as a KITTI folder (no ring field, no per-point time): every
    frame registered, APE under 2 cm and RPE under 1 cm per frame against the exact poses."""
    from lidarnn.sim import simulate_sequence

    r = simulate_sequence(
        tmp_path / "00",
        format="kitti",
        beams="hdl64",
        frames=8,
        speed_mps=8.0,
        yaw_rate_dps=15.0,
        seed=5,
    )
    stamps, poses = evaluation.read_tum(r["tum"])
    run = pipeline.run(tmp_path / "00")
    assert not run.flag_counts() and len(run.results) == 8
    acc = evaluation.evaluate(run.stamps_ns, run.poses, stamps - stamps[0], poses)
    assert acc["ape_m"]["rmse"] < 0.02 and acc["rpe_m"]["rmse"] < 0.01, acc


def test_threads_share_a_sequence_each_frame_once(tmp_path, drive):
    import threading

    _, frames, _ = drive
    for f in frames:
        formats.write_frame(tmp_path / f"{f.meta['stamp_ns']}.pcd", f)
    s = lidarnn.open(tmp_path)
    got, errors = [], []

    def read():
        try:
            got.extend(f.index for f in s)
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=read) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and sorted(got) == list(range(len(frames)))
    assert s.stats()["frames"] == len(frames)


def test_organized_pointcloud2_round_trips_to_the_same_grids(tmp_path, drive):
    """decode -> organized PointCloud2 (height = rings, NaN where no return, as ouster-ros and
    lidarnn write them) -> open: exactly the decoded grids; rows stored top beam first too."""
    from lidarnn import pointcloud2

    _, frames, _ = drive
    for flip in (False, True):
        clouds = []
        for f in frames:
            xyz, fields = formats.frame_to_fields(f, organized=True)
            rel = np.where(f.valid.reshape(-1), fields["stamp_ns"] - f.meta["stamp_ns"], 0)
            if flip:  # ouster-ros: row 0 is the top beam
                order = np.arange(f.valid.size).reshape(f.shape)[::-1].reshape(-1)
                xyz, rel, fields = xyz[order], rel[order], {k: v[order] for k, v in fields.items()}
            clouds.append(
                (
                    f.meta["stamp_ns"],
                    xyz,
                    {
                        "intensity": fields["intensity"].astype(np.float32),
                        "t": rel.astype(np.uint32),
                    },
                )
            )
        bag = tmp_path / f"organized_{flip}"
        pointcloud2.write_cloud_bag(bag, clouds, layout="ouster", height=frames[0].rings)
        s = lidarnn.open(bag)
        out = list(s)
        assert s.info()["ring_source"] == "organized"
        for a, b in zip(out, frames):
            assert a.shape == b.shape
            np.testing.assert_array_equal(a.valid, b.valid)
            np.testing.assert_array_equal(a.xyz[a.valid], b.xyz[b.valid])
            np.testing.assert_array_equal(a.stamp_ns[a.valid], b.stamp_ns[b.valid])


def test_a_bag_with_neither_packets_nor_clouds_names_its_topics(tmp_path):
    from lidarnn import pointcloud2
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    String = store.types["std_msgs/msg/String"]
    pointcloud2.write_bag(tmp_path / "b", [("/chatter", 1, String(data="hi"))], "sqlite3")
    with pytest.raises(
        lidarnn.Error,
        match=r"no packet-scan or sensor_msgs/msg/PointCloud2 "
        r"topic.*/chatter",
    ):
        lidarnn.open(tmp_path / "b")


# ---- damaged times (found by fuzz/fuzz_sequence.py and fuzz/fuzz_pointcloud2.py) -------------


# numpy's "invalid value encountered in cast" (a float made an integer it does not fit: garbage,
# silently) as an error
no_invalid_casts = pytest.mark.filterwarnings(
    "error:invalid value encountered in cast:RuntimeWarning"
)


@no_invalid_casts
def test_damaged_point_times_cost_those_points_only(tmp_path):
    """One damaged time (NaN, 6e37 s, past int64 ns) made numpy casts of garbage (INT64_MIN
    stamps) and, being the largest, turned a field of relative times absolute: every point
    near 1970. Now the median time decides, and a damaged time is 0 (no time)."""
    cloud_ns = 1_700_000_000_000_000_000
    rel = np.linspace(0.0, 0.099, 50).astype(np.float32)
    rel[::5], rel[1] = np.float32(6e37), np.nan
    good = np.isfinite(rel) & (rel < 1)
    got = sequence.point_stamps_ns({"time": rel}, cloud_ns)
    assert not sequence.has_absolute_times({"time": rel})
    want = cloud_ns + np.rint(rel[good].astype(np.float64) * 1e9).astype(np.int64)
    np.testing.assert_array_equal(got[good], want)
    assert (got[~good] == 0).all()
    # absolute seconds (rslidar_sdk, Hesai): the same
    absolute = 1.7e9 + np.linspace(0.25, 0.34, 50)
    absolute[::7], absolute[3] = 1e30, np.nan
    good = np.abs(absolute) < 1e10
    got = sequence.point_stamps_ns({"timestamp": absolute}, 0)
    assert sequence.has_absolute_times({"timestamp": absolute})
    assert np.abs(got[good] - np.rint(absolute[good] * 1e9)).max() < 1000
    assert (got[~good] == 0).all()
    # absolute uint64 ns past int64, and a relative-looking one among absolute ones
    ns = np.array([cloud_ns, 2**63 + 5, cloud_ns + 7, 12], np.uint64)
    assert sequence.point_stamps_ns({"stamp_ns": ns}, 0).tolist() == [cloud_ns, 0, cloud_ns + 7, 0]
    # through a folder: the frame's stamp is the earliest known time, not 0 or garbage
    xyz = np.random.default_rng(5).normal(size=(50, 3)).astype(np.float32) * 10
    (tmp_path / "pt").mkdir()
    formats.write_pcd(tmp_path / "pt" / "000000.pcd", xyz, {"timestamp": absolute})
    f = next(iter(lidarnn.open(tmp_path / "pt")))
    known = f.stamp_ns[f.valid & (f.stamp_ns != 0)]
    assert f.meta["stamp_ns"] == known.min() and known.min() >= 1_700_000_000_250_000_000
    assert known.max() <= 1_700_000_000_340_000_000 and f.stamp_ns.min() == 0


@no_invalid_casts
def test_stamps_from_names_and_times_txt_past_int64(tmp_path):
    """File names of 20 digits past int64 nanoseconds (or seconds past 9.2e9) raised
    OverflowError: they are no stamps. A times.txt of NaN (or past int64 ns) made garbage
    stamps, one that is not text a UnicodeDecodeError naming no file: both a clear error."""
    xyz = np.random.default_rng(6).normal(size=(50, 3)).astype(np.float32) * 10
    for name in ("99999999999999999990", "9999999999.5"):
        d = tmp_path / name
        d.mkdir()
        formats.write_pcd(d / f"{name}.pcd", xyz)
        assert sequence.file_stamps_ns(sequence.list_scans(d)[0]) == (None, "")
        s = lidarnn.open(d)
        assert [f.meta["stamp_ns"] for f in s] == [0] and s.info()["stamp_source"] == "period"
    kitti = tmp_path / "kitti"
    kitti.mkdir()
    formats.write_kitti_bin(kitti / "000000.bin", xyz, np.zeros(len(xyz), np.float32))
    for text, match in (
        (b"nan\n", "stamp 1 \\(nan\\) is not a time"),
        (b"1e10\n", "stamp 1 .* is not a time"),
        (b"\xff\xfe1\n", "times.txt: not a text file"),
    ):
        (kitti / "times.txt").write_bytes(text)
        with pytest.raises(lidarnn.Error, match=match):
            lidarnn.open(kitti)


@no_invalid_casts
def test_column_field_values_off_the_grid_are_dropped(tmp_path):
    """A column field (used when columns are given) was cast to int32 as it came: NaN warned
    and became INT32_MIN, 2**32 + 5 wrapped to column 5. Values off the grid find no cell,
    counted as dropped."""
    rng = np.random.default_rng(7)
    xyz = rng.normal(size=(40, 3)).astype(np.float32) * 10
    column = np.arange(40, dtype=np.float64)
    column[[3, 9, 17]] = [np.nan, 1e12, -1]
    d = tmp_path / "float"
    d.mkdir()
    formats.write_pcd(d / "000000.pcd", xyz, {"column": column})
    big = tmp_path / "int64"
    big.mkdir()
    formats.write_pcd(
        big / "000000.pcd",
        xyz,
        {"column": np.where(np.arange(40) == 5, 2**32 + 5, np.arange(40)).astype(np.int64)},
    )
    f = next(iter(lidarnn.open(d, columns=64, rings=1)))
    g = next(iter(lidarnn.open(big, columns=64, rings=1)))
    assert f.meta["points_dropped"] == 3 and f.num_valid == 37
    assert g.meta["points_dropped"] == 1 and not g.valid[:, 5].any()


def test_a_sparse_ring_less_cloud_gets_a_bounded_grid(tmp_path):
    rng = np.random.default_rng(8)
    d = rng.normal(size=(190, 3))
    xyz = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(2, 30, (190, 1))
    np.save(tmp_path / "000000.npy", xyz.astype(np.float32))
    s = lidarnn.open(tmp_path)
    f = next(iter(s))
    assert s.info()["ring_source"] == "uniform"
    assert f.valid.size <= max(360 * f.rings, 32 * 190)
    assert f.meta["points_in"] == f.num_valid + f.meta["points_dropped"] + f.meta["points_invalid"]


def test_empty_first_clouds_are_frames_and_the_grid_fits_the_rest(tmp_path, drive):
    _, frames, _ = drive
    for i in range(2):
        np.save(tmp_path / f"{i:06d}.npy", np.zeros((100, 3), np.float32))  # a sensor starting up
    for i, f in enumerate(frames[:3], start=2):
        np.save(tmp_path / f"{i:06d}.npy", f.points())
    s = lidarnn.open(tmp_path)
    out = list(s)
    assert len(out) == 5 and out[0].num_valid == 0 and out[2].num_valid > 0
    assert s.stats()["points_invalid"] == 200
    empty = tmp_path / "empty"
    empty.mkdir()
    np.save(empty / "000000.npy", np.full((10, 3), np.nan, np.float32))
    with pytest.raises(lidarnn.Error, match="holds a usable point"):
        list(lidarnn.open(empty))
    with pytest.raises(lidarnn.Error, match="no usable point"):
        sequence.fit_grid([sequence.Cloud(np.full((5, 3), np.nan, np.float32), {})])
