"""lidarnn.organize: unorganized clouds -> organized frames, on synthetic and real clouds."""

import re

import numpy as np
import pytest

import lidarnn
from lidarnn import _core, formats


RS16_DEG = np.arange(-15.0, 16.0, 2.0)
HDL32_DEG = -30.67 + np.arange(32) * (4.0 / 3.0)  # HDL-32E nominal: 1.33 deg apart


from conftest import real_file as data_file  # noqa: E402  (skip locally, fail under CI)


def capture(angles=RS16_DEG, columns=1800, split_deg=0.0, jitter=0.1, seed=1):
    """A cloud in firing order (column by column, every ring), 10 % of returns missing, with the
    cell each point belongs to, an intensity and a time per point."""
    rng = np.random.default_rng(seed)
    ring, col = np.meshgrid(np.arange(len(angles)), np.arange(columns), indexing="xy")
    ring, col = ring.reshape(-1), col.reshape(-1)
    keep = rng.uniform(size=ring.size) >= 0.1
    ring, col = ring[keep], col[keep]
    az = np.radians(
        split_deg + (col + 0.5 + rng.uniform(-jitter, jitter, col.size)) * 360.0 / columns
    )
    el = np.radians(angles[ring])
    r = rng.uniform(1.0, 60.0, ring.size)
    # azimuth = atan2(-y, x): clockwise seen from above
    xyz = np.column_stack(
        [r * np.cos(el) * np.cos(az), -r * np.cos(el) * np.sin(az), r * np.sin(el)]
    ).astype(np.float32)
    intensity = rng.integers(0, 256, ring.size).astype(np.uint8)
    stamp = 1_700_000_000_000_000_000 + np.arange(ring.size, dtype=np.int64) * 1000
    return xyz, ring, col, intensity, stamp


def assert_cells(frame, xyz, ring, col, intensity=None, stamp=None):
    np.testing.assert_array_equal(frame.valid[ring, col], True)
    assert frame.num_valid == len(xyz)
    np.testing.assert_array_equal(frame.xyz[ring, col], xyz)
    if intensity is not None:
        np.testing.assert_array_equal(frame.intensity[ring, col], intensity)
    if stamp is not None:
        np.testing.assert_array_equal(frame.stamp_ns[ring, col], stamp)


def test_estimates_rings_and_columns_and_carries_fields():
    xyz, ring, col, intensity, stamp = capture()
    pts = np.column_stack([xyz, intensity])  # column 3 is the intensity
    for rings in (None, 16):
        f = lidarnn.organize(pts, rings=rings, stamp_ns=stamp)
        assert f.shape == (16, 1800) and f.sensor == "organized"
        np.testing.assert_allclose(f.vertical_deg, RS16_DEG, atol=0.05)
        assert f.meta == {"collisions": 0, "dropped": 0}
        assert f.column_step_deg == 0.2 and f.stamp_source == "sensor"
        assert_cells(f, xyz, ring, col, intensity, stamp)
        assert np.isnan(f.xyz[~f.valid]).all() and (f.stamp_ns[~f.valid] == 0).all()
        assert f.stamp == stamp[0]


def test_given_angles_columns_and_split():
    xyz, ring, col, intensity, _ = capture(columns=900, split_deg=-77.5, jitter=0.4, seed=2)
    f = lidarnn.organize(
        xyz, vertical_angles_deg=RS16_DEG[::-1], columns=900, split_deg=-77.5, intensity=intensity
    )
    np.testing.assert_array_equal(f.vertical_deg, RS16_DEG)
    assert f.split_deg == -77.5 and f.column_step_deg == 0.4 and f.stamp_source == "none"
    assert_cells(f, xyz, ring, col, intensity)
    assert (f.stamp_ns == 0).all()


def test_collisions_keep_the_best_centred_point():
    xyz, ring, col, _, _ = capture(columns=1800, jitter=0.3, seed=3)
    f = lidarnn.organize(xyz, vertical_angles_deg=RS16_DEG, columns=900)  # two firings per cell
    assert f.meta["collisions"] == len(xyz) - f.num_valid > 0
    x, y = xyz[:, 0].astype(np.float64), xyz[:, 1].astype(np.float64)
    az = np.degrees(np.arctan2(-y, x)) % 360
    step = 360.0 / 900
    off = np.abs(az - (np.floor(az / step) + 0.5) * step)  # as the kernel computes it
    best = {}
    for i in np.argsort(off, kind="stable"):  # nearest the centre first, then the lower index
        best.setdefault((ring[i], col[i] // 2), i)
    kept = np.array(sorted(best.values()))
    got = f.xyz[ring[kept], col[kept] // 2]
    differ = np.flatnonzero(np.any(got != xyz[kept], axis=1))
    # the kernel's atan2 is within 1.4e-5 deg: only points that near a tie may swap
    assert differ.size <= 5
    for k in differ:
        other = np.flatnonzero(np.all(xyz == got[k], axis=1))[0]
        assert abs(off[other] - off[kept[k]]) < 1e-4


def test_shuffled_cloud_uses_few_collision_columns():
    xyz, *_ = capture(columns=360, jitter=0.3, seed=4)
    shuffled = xyz[np.random.default_rng(5).permutation(len(xyz))]
    f = lidarnn.organize(shuffled, vertical_angles_deg=RS16_DEG)
    assert f.meta["collisions"] < 0.01 * len(xyz) and f.columns > 360


def test_paths_give_the_same_frame(tmp_path):
    xyz, ring, col, intensity, stamp = capture(seed=6)
    want = lidarnn.organize(xyz, intensity=intensity, stamp_ns=stamp)
    formats.write_pcd(tmp_path / "c.pcd", xyz, {"intensity": intensity, "stamp_ns": stamp})
    formats.write_ply(tmp_path / "c.ply", xyz, {"scalar_intensity": intensity.astype(np.float32)})
    formats.write_kitti_bin(tmp_path / "c.bin", xyz, intensity / np.float32(255))
    np.save(tmp_path / "c.npy", np.column_stack([xyz, intensity]).astype(np.float32))
    for name in ("c.pcd", "c.ply", "c.bin", "c.npy"):
        f = lidarnn.organize(tmp_path / name)
        np.testing.assert_array_equal(f.xyz, want.xyz, err_msg=name)
        np.testing.assert_array_equal(f.intensity, want.intensity, err_msg=name)
        if name == "c.pcd":
            np.testing.assert_array_equal(f.stamp_ns, want.stamp_ns)
    formats.write_frame(tmp_path / "f.npz", want)
    again = lidarnn.organize(
        tmp_path / "f.npz", vertical_angles_deg=want.vertical_deg, columns=want.columns
    )
    np.testing.assert_array_equal(again.xyz, want.xyz)
    np.testing.assert_array_equal(again.stamp_ns, want.stamp_ns)


def test_intensity_conventions():
    xyz = np.array([[10, 0, 0], [0, 10, 0], [-10, 0, 0]], np.float32)
    f = lidarnn.organize(
        xyz, vertical_angles_deg=[0.0], columns=4, intensity=np.array([0.0, 0.5, 1.0], np.float32)
    )  # KITTI reflectance
    assert sorted(f.intensity[f.valid]) == [0, 128, 255]
    f = lidarnn.organize(
        xyz, vertical_angles_deg=[0.0], columns=4, intensity=np.array([3.4, 300.0, np.nan])
    )
    assert sorted(f.intensity[f.valid]) == [0, 3, 255]
    f = lidarnn.organize(
        xyz, vertical_angles_deg=[0.0], columns=4, intensity=np.array([7, 70000, 0], np.uint32)
    )
    assert sorted(f.intensity[f.valid]) == [0, 7, 255]


def test_degenerate_clouds():
    f = lidarnn.organize(np.zeros((0, 3), np.float32))
    assert f.shape == (0, 0) and f.meta == {"collisions": 0, "dropped": 0}
    f = lidarnn.organize(np.full((5, 4), np.nan), vertical_angles_deg=RS16_DEG)
    assert f.shape == (16, 0) and f.meta["dropped"] == 5 and f.column_step_deg == 0.0
    f = lidarnn.organize(np.array([[3.0, 4.0, 0.0]]))  # one point is no clear ring
    assert f.num_valid == 0 and f.meta["dropped"] == 1
    f = lidarnn.organize(np.array([[3.0, 4.0, 0.0, 9.0]]), rings=1)
    assert f.shape == (1, 1) and f.intensity[0, 0] == 9


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"points": np.zeros((4, 2))}, "points must be a numeric (N, 3) or (N, >=4) array"),
        (
            {"points": np.zeros((4, 3)), "vertical_angles_deg": [1.0, 2.0], "rings": 3},
            "rings=3 but 2 vertical angles",
        ),
        ({"points": np.zeros((4, 3)), "vertical_angles_deg": []}, "non-empty list of angles"),
        ({"points": np.zeros((4, 3)), "intensity": np.zeros(3)}, "intensity must be numeric (4,)"),
        ({"points": np.zeros((4, 3)), "stamp_ns": np.zeros(4)}, "stamp_ns must be integer (4,)"),
        ({"points": np.zeros((4, 3)), "vertical_angles_deg": [1.0, 1.0]}, "given twice"),
        ({"points": np.zeros((4, 3)), "columns": 10**6}, "columns must be in [0, 36000]"),
        ({"points": np.zeros((4, 3)), "rings": -2}, "rings must be >= 0"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        lidarnn.organize(**kwargs)


def test_core_validates_its_array():
    good = np.zeros((4, 3), np.float32)
    assert _core.organize(good, None, 0, 0, 0.0)["dropped"] == 4
    for bad, message in (
        (good.astype(np.float64), "float32"),
        (np.zeros((4, 4), np.float32), "(N, 3), got (4, 4)"),
        (np.zeros((8, 3), np.float32)[::2], "C-contiguous"),
        (np.zeros(3, np.float32), "got (3,)"),
    ):
        with pytest.raises(ValueError, match=re.escape(message)):
            _core.organize(bad, None, 0, 0, 0.0)


@pytest.mark.parametrize("name", ["source.ply", "target.ply"])
def test_real_hdl32_ply(name):
    path = data_file(f"scan-pair-hdl32/small_gicp/{name}")
    xyz, fields = formats.read_points(path)
    usable = np.count_nonzero(np.linalg.norm(xyz, axis=1) > 0)  # the file pads with (0, 0, 0)
    f = lidarnn.organize(path)
    assert f.rings == 32
    np.testing.assert_allclose(f.vertical_deg, HDL32_DEG, atol=0.02)
    assert f.meta["dropped"] == len(xyz) - usable  # only the padding
    # the firing step (~0.166 deg: HDL-32E at ~10 Hz, 2100-2250 columns) widened until under
    # 0.2 % of the points collide (near points seen through the lens offset)
    assert f.meta["collisions"] == usable - f.num_valid
    assert f.num_valid >= 0.998 * usable
    assert any(
        lo * k <= f.columns <= hi * k for lo, hi in [(2100, 2250)] for k in (1.0, 1.25, 1.5, 2.0)
    )
    src = _core.organize(xyz, None, 0, 0, 0.0)["source_index"]  # the cell -> point map
    np.testing.assert_array_equal(f.xyz[f.valid], xyz[src[f.valid]])
    np.testing.assert_array_equal(
        f.intensity[f.valid], np.rint(fields["scalar_intensity"][src[f.valid]])
    )


def test_a_kitti_scan_in_laser_order_keeps_every_laser():
    """A 64-beam scan stored laser after laser (as KITTI's): one row per laser, over 90 % of
    the points placed, without rings or angles given."""
    from lidarnn.sim import simulate_clouds

    f = simulate_clouds(beams="hdl64", frames=1, order="laser", seed=2)["frames"][0]
    g = lidarnn.organize(np.column_stack([f["xyz"], f["intensity"]]))
    assert g.rings == 64 and g.num_valid >= 0.9 * len(f["xyz"])
