"""RS-16 round trip: simulator -> real packets -> decoder recovers every simulated point."""

from __future__ import annotations

import numpy as np
import pytest

import lidarnn
from lidarnn import _core


def _cells(frames, ret=0):
    """(stamp_ns, channel) -> (xyz, raw, azimuth, frame, ring, column) of every valid cell."""
    out = {}
    for f in frames:
        g = f if ret == 0 else f.second
        rr, cc = np.nonzero(g.valid)
        for r, c in zip(rr, cc):
            out[(int(g.stamp_ns[r, c]), int(f.channel_of_ring[r]))] = (
                g.xyz[r, c],
                int(g.raw_distance[r, c]),
                int(g.azimuth_cdeg[r, c]),
                f.index,
                r,
                c,
            )
    return out


@pytest.mark.parametrize("fixture,returns", [("sim_single", 1), ("sim_dual", 2)])
def test_every_point_recovered_within_quantum(request, fixture, returns):
    path, truth = request.getfixturevalue(fixture)
    frames = list(lidarnn.open(path))
    assert frames, "no frames decoded"
    res = frames[0].calibration["distance_resolution_m"]
    collisions = sum(f.meta["collisions"] for f in frames)
    for ret in range(returns):
        cells = _cells(frames, ret)
        sel = truth["ret"] == ret
        keys = list(zip(truth["stamp_ns"][sel].tolist(), truth["channel"][sel].tolist()))
        found = [k in cells for k in keys]
        missing = len(keys) - sum(found)
        # only firings that lost a column to a neighbour (counted) may be missing: 16 lasers each
        assert missing <= 16 * collisions, (missing, collisions)
        assert len(cells) == sum(found), "decoded points that the simulator never made"
        xyz_true = truth["xyz"][sel][np.asarray(found)]
        got = np.array([cells[k][0] for k, ok in zip(keys, found) if ok], dtype=np.float64)
        err = np.linalg.norm(got - xyz_true, axis=1)
        # half a distance unit of quantisation along the ray, plus float32 rounding
        assert err.max() <= res / 2 + 1e-4, err.max()
        raw = np.array([cells[k][1] for k, ok in zip(keys, found) if ok])
        assert np.array_equal(raw, truth["raw"][sel][np.asarray(found)])
        az = np.array([cells[k][2] for k, ok in zip(keys, found) if ok])
        assert np.array_equal(az, truth["azimuth_cdeg"][sel][np.asarray(found)])


def test_fixed_point_path_on_the_round_trip(sim_single):
    path, truth = sim_single
    worst_mm = 0.0
    for f in lidarnn.open(path):
        v = f.valid
        chan = np.broadcast_to(f.channel_of_ring[:, None], v.shape)[v].astype(np.uint8)
        raw, az = f.raw_distance[v], f.azimuth_cdeg[v]
        q = _core.convert_fixed(raw, chan, az, f.calibration)
        ref = _core.convert_reference(raw, chan, az, f.calibration)
        worst_mm = max(worst_mm, np.abs(q - ref * 1000.0).max())
        # the float path is the same geometry
        assert np.abs(f.xyz[v] - ref).max() < 1e-4
    assert worst_mm <= 0.6  # per axis: 0.5 mm rounding + < 0.1 mm from the tables


def test_columns_are_fixed_directions(sim_single):
    path, _ = sim_single
    frames = list(lidarnn.open(path))
    step = frames[0].column_step_deg
    assert frames[0].shape == (16, 1800) and step == pytest.approx(0.2)
    for f in frames:
        has = f.azimuth_cdeg[0] != 0xFFFF  # ring 0 = channel 0: the firing's own azimuth
        az = f.azimuth_cdeg[0][has].astype(np.int64)
        col = np.nonzero(has)[0]
        assert np.all(az // 20 == col), "a firing landed outside its column"


def test_frames_split_at_zero_and_time_runs(sim_single):
    path, truth = sim_single
    frames = list(lidarnn.open(path))
    assert len(frames) in (3, 4)  # 3 revolutions (+ the partial one the capture ends in)
    for a, b in zip(frames, frames[1:]):
        assert a.meta["end_stamp_ns"] < b.meta["stamp_ns"]
        # about 100 ms per revolution at 600 rpm
        assert b.meta["stamp_ns"] - a.meta["stamp_ns"] == pytest.approx(1e8, rel=0.02)
    f = frames[1]
    assert f.stamp_source == "sensor"
    assert f.calibration["source"] == "difop"
    assert 0 < f.meta["collisions"] <= 4  # 1801.8 firings into 1800 columns
    assert f.num_valid > 20000


def test_ring_order_is_elevation(sim_single):
    path, _ = sim_single
    f = next(iter(lidarnn.open(path)))
    assert np.all(np.diff(f.vertical_deg) > 0)
    el = np.degrees(np.arctan2(f.xyz[..., 2], np.hypot(f.xyz[..., 0], f.xyz[..., 1])))
    med = np.nanmedian(np.where(f.valid, el, np.nan), axis=1)
    assert np.all(np.diff(med) > 0)
