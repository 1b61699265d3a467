"""RS-Helios on the real capture (tier4/nebula, labelled Helios-16P): the unit is a 32-laser
RS-Helios-5515, which sensor="auto" detects from the late DIFOP; sensor="helios16p" keeps nebula's
16-laser reading, checked against nebula's 4 reference clouds (docs/sensors.md).

16P reading vs nebula: each reference cloud is one of our frames (best overlap; the names are bag
times, our stamps the unit's own unsynchronised 2017 clock); 99.8 % of its ~15,500 points have one
of ours within 1 cm, median 0.05 mm. nebula drops returns below 0.2 m (its MIN_RANGE; ours is
rs_driver's 0.1 m); the 0.2 % beyond 1 cm are far points, where nebula's slot azimuth table
(3.15 us steps over 111.12 us) puts a slot up to 2-3 cdeg from ours (1.73 us over 55.56 us).

5515 reading: its lasers 0-15 are nebula's first firing (the reference points agree); the same
returns of slots 20-31 lie on one floor plane with the DIFOP's angles 20-31, and on no plane, nor
on the first-half surfaces, with nebula's reuse of angles 0-15.
"""

from __future__ import annotations

import numpy as np
import pytest

import lidarnn
from conftest import real_file

PCAP = "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap"
CSV = "robosense-helios16p/RobosenseHelios16P_calibration.csv"
REFS = ["1691031766781547066", "1691031766880833506", "1691031766980937333", "1691031767081713313"]


RX = 0.03498


def load_pcd(path):
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("DATA")) + 1
    return np.loadtxt(lines[start:])  # x y z intensity return_type channel azimuth elev dist t


def nearest(a, b, radius=0.01, chunk=64):
    """Distance from each row of a to its nearest row of b, exact up to `radius` (m), else inf
    or an upper bound: a sweep along x (both sorted) with brute force in chunks, no scipy."""
    oa, ob = np.argsort(a[:, 0]), np.argsort(b[:, 0])
    a, b = a[oa], b[ob]
    out = np.full(len(a), np.inf)
    for i in range(0, len(a), chunk):
        q = a[i : i + chunk]
        lo, hi = np.searchsorted(b[:, 0], [q[0, 0] - radius, q[-1, 0] + radius])
        if hi > lo:
            c = b[lo:hi]
            d2 = ((q[:, None, :] - c[None, :, :]) ** 2).sum(-1)
            out[i : i + chunk] = np.sqrt(d2.min(1))
    res = np.empty_like(out)
    res[oa] = out
    return res


def slot_points(f, slots):
    """(N, 3) xyz, raw distance (m), slot azimuth (cdeg), slot of the valid cells in `slots`."""
    ch = np.asarray(f.channel_of_ring)
    m = f.valid & np.isin(ch, list(slots))[:, None]
    slot = np.broadcast_to(ch[:, None], f.valid.shape)[m].astype(np.int64)
    return (
        f.xyz[m].astype(np.float64),
        f.raw_distance[m] * 0.0025,
        f.azimuth_cdeg[m].astype(np.float64),
        slot,
    )


def to_xyz(dist, az_cdeg, v_deg, h_deg):
    """rs_driver's conversion (x forward, y left, clockwise azimuth, lens RX off the axis)."""
    a, t, v = np.deg2rad(az_cdeg / 100), np.deg2rad(az_cdeg / 100 + h_deg), np.deg2rad(v_deg)
    return np.stack(
        [
            dist * np.cos(v) * np.cos(t) + RX * np.cos(a),
            -dist * np.cos(v) * np.sin(t) - RX * np.sin(a),
            dist * np.sin(v),
        ],
        1,
    )


def fit_plane(p, band=0.05):
    """Plane through p with outliers beyond `band` (m) left out: unit normal (z up), point,
    RMS of the inliers, inlier mask; seeded by the points near the median height."""
    keep = np.abs(p[:, 2] - np.median(p[:, 2])) < 2 * band
    for _ in range(6):
        c = p[keep].mean(0)
        n = np.linalg.svd(p[keep] - c, full_matrices=False)[2][2]
        n = n if n[2] > 0 else -n
        r = (p - c) @ n
        keep = np.abs(r) < band
    return n, c, float(np.sqrt(np.mean(r[keep] ** 2))), keep


@pytest.fixture(scope="module")
def frames():
    s = lidarnn.open(real_file(PCAP), sensor="helios16p")
    return s, list(s)


@pytest.fixture(scope="module")
def auto_frames():
    s = lidarnn.open(real_file(PCAP))
    return s, list(s)


def test_helios16p_forced_late_difop_used(frames):
    s, fr = frames
    assert s.sensor == "helios16p"
    assert 4 <= len(fr) <= 6  # 5 revolutions; the capture starts and ends mid-revolution
    st = s.stats()
    assert st["data_packets"] == 750 and st["info_packets"] == 1
    assert st.get("sensor_time_invalid_used_capture_time", 0) == 0
    assert st["difop_says_32_beams"] == 1  # the 16P reading is kept, but flagged
    for f in fr:
        assert f.shape == (16, 3600) and f.column_step_deg == pytest.approx(0.1)
        assert f.calibration["source"] == "difop"  # the DIFOP is packet 543: earlier ones waited
        assert f.calibration["distance_resolution_m"] == pytest.approx(0.0025)
    inf = s.info()
    assert inf["rpm"] == 600 and inf["return_mode"] == "strongest"
    full = [f for f in fr if f.num_valid > 20000]
    assert len(full) >= 4
    # the unit's clock (valid but unsynchronised: 2017-01-06), 100 ms a revolution
    t = np.array([f.meta["stamp_ns"] for f in full])
    assert np.all(np.abs(t / 1e9 - 1483724884.5) < 1.0)
    assert np.allclose(np.diff(t)[1:], 1e8, atol=2e5)  # the first frame is partial


def test_helios_16_row_file_means_16p(frames):
    _, fr = frames
    csv = real_file(CSV)
    s = lidarnn.open(real_file(PCAP), calibration_file=str(csv))  # auto
    ff = list(s)
    assert s.sensor == "helios16p" and len(ff) == len(fr)
    file_angles = np.loadtxt(csv, delimiter=",")
    for a, b in zip(fr, ff):
        assert b.calibration["source"].startswith("file:")
        # DIFOP (0.01 deg) against the CSV: the same angles
        assert np.abs(np.asarray(a.calibration["vertical_deg"]) - file_angles[:, 0]).max() < 0.01
        assert np.abs(np.asarray(a.calibration["horizontal_deg"]) - file_angles[:, 1]).max() < 0.01
        assert np.array_equal(a.valid, b.valid)
        assert np.nanmax(np.abs(a.xyz - b.xyz)) < 1e-4


def best_frame(ref, clouds):
    """Index of the cloud this reference was made from: best overlap on a sample."""
    return int(np.argmax([np.mean(nearest(ref[::50], p) < 0.01) for p in clouds]))


def test_helios16p_geometry_matches_nebula_reference(frames):
    _, fr = frames
    ours = [f.xyz[f.valid].astype(np.float64) for f in fr]
    used = set()
    for name in REFS:
        ref = load_pcd(real_file(f"robosense-helios16p/{name}.pcd"))[:, :3]
        k = best_frame(ref, ours)
        assert k not in used
        used.add(k)
        d = nearest(ref, ours[k])
        matched = d < 0.01
        assert matched.mean() > 0.99, matched.mean()
        assert np.median(d) < 0.001
        # nebula keeps only returns from 0.2 m (its MIN_RANGE): ours below are the rest
        f = fr[k]
        dist_m = f.raw_distance[f.valid] * 0.0025
        assert abs((dist_m >= 0.2).sum() - len(ref)) < 0.02 * len(ref)


def test_helios_auto_detects_5515_from_late_difop(auto_frames):
    s, fr = auto_frames
    assert s.sensor == "helios5515"
    assert 4 <= len(fr) <= 6
    st = s.stats()
    assert st["data_packets"] == 750 and st["info_packets"] == 1
    assert st.get("difop_says_32_beams", 0) == 0
    for f in fr:
        assert f.sensor == "helios5515"
        assert f.shape == (32, 1800) and f.column_step_deg == pytest.approx(0.2)
        cal = f.calibration
        assert cal["source"] == "difop" and len(cal["vertical_deg"]) == 32
        assert cal["vertical_deg"][0] == pytest.approx(14.94)
        assert cal["vertical_deg"][31] == pytest.approx(-53.7)
    inf = s.info()
    assert inf["rpm"] == 600 and inf["return_mode"] == "strongest" and inf["channels"] == 32
    assert sum(f.num_valid > 20000 for f in fr) >= 4


def test_helios5515_first_half_is_nebulas_first_firing(auto_frames):
    _, fr = auto_frames
    first = [slot_points(f, range(16)) for f in fr]
    clouds = [p for p, *_ in first]
    for name in REFS:
        ref = load_pcd(real_file(f"robosense-helios16p/{name}.pcd"))[:, :3]
        p, dist, _, _ = first[best_frame(ref, clouds)]
        d = nearest(p[dist >= 0.2], ref)  # where both have a point: nebula's 0.2 m gate
        print(f"{name}: {len(d)} slot 0-15 points, {np.mean(d < 0.01):.4f} within 1 cm of nebula")
        assert np.mean(d < 0.01) > 0.99


def test_helios5515_floor_is_one_plane_16p_reading_is_not(auto_frames):
    _, fr = auto_frames
    fr = [f for f in fr if f.num_valid > 20000]
    v = np.asarray(fr[0].calibration["vertical_deg"])
    h = np.asarray(fr[0].calibration["horizontal_deg"])
    pts = [slot_points(f, range(32)) for f in fr]
    p = np.concatenate([q[0] for q in pts])
    dist = np.concatenate([q[1] for q in pts])
    az = np.concatenate([q[2] for q in pts])
    slot = np.concatenate([q[3] for q in pts])
    # the conversion here is the decoder's (so the 16P reading below is a fair one)
    assert np.abs(to_xyz(dist, az, v[slot], h[slot]) - p).max() < 1e-3

    # below the clutter around the sensor; about half of it is floor, the rest objects and a
    # lower area 5 m away
    low = p[:, 2] < -0.5
    n, c, rms, keep = fit_plane(p[low])
    floor = np.flatnonzero(low)[keep]
    tilt = np.degrees(np.arccos(n[2]))
    lasers = np.unique(slot[floor])
    print(
        f"5515 floor: {len(floor)} of {low.sum()} points below -0.5 m, height {c @ n:.3f} m, "
        f"tilt {tilt:.2f} deg, RMS {100 * rms:.2f} cm, lasers {lasers.min()}-{lasers.max()}"
    )
    assert len(floor) > 0.4 * low.sum() and rms < 0.03 and tilt < 5
    assert -0.75 < c @ n < -0.55
    # the same plane from disjoint sets of lasers: even / odd (-4 / +3.6 deg offsets), and upper
    # / lower elevations; a wrong vertical angle or slot order would tilt or lift one of them
    for name, a in [("even/odd", slot[floor] % 2 == 0), ("slots 20-25/26-31", slot[floor] < 26)]:
        na, ca, ra, _ = fit_plane(p[floor][a])
        nb_, cb, rb, _ = fit_plane(p[floor][~a])
        dn = np.degrees(np.arccos(min(1.0, na @ nb_)))
        dz = abs(ca @ n - cb @ n)
        print(
            f"  {name}: planes {dn:.2f} deg and {100 * dz:.2f} cm apart, RMS {100 * ra:.2f} / "
            f"{100 * rb:.2f} cm"
        )
        assert dn < 2 and dz < 0.02
    # and every laser with a ring of floor points (>= 200; 10-15 see only far bits), on it
    r = (p[floor] - c) @ n
    off = {int(s): np.mean(r[slot[floor] == s]) for s in lasers if np.sum(slot[floor] == s) >= 200}
    print(
        "  mean height above the plane by laser (cm):",
        " ".join(f"{s}:{100 * o:+.1f}" for s, o in off.items()),
    )
    assert min(off) <= 20 and max(np.abs(list(off.values()))) < 0.02

    # nebula's reading of the same returns: slot 16 + k as laser k (angles k, same slot azimuth)
    f2 = floor[slot[floor] >= 16]
    k = slot[f2] - 16
    p16 = to_xyz(dist[f2], az[f2], v[k], h[k])

    def lsq(q):  # one plane through all of them, no outlier left out: RMS, per-laser heights
        c = q.mean(0)
        n = np.linalg.svd(q - c, full_matrices=False)[2][2]
        r = (q - c) @ n
        return np.sqrt(np.mean(r**2)), np.ptp([np.mean(r[k == j]) for j in np.unique(k)])

    rms32, spread32 = lsq(p[f2])
    rms16, spread16 = lsq(p16)
    print(
        f"slots 16-31 floor returns, one plane: 5515 RMS {100 * rms32:.2f} cm, lasers' mean "
        f"heights {100 * spread32:.1f} cm apart; 16P RMS {100 * rms16:.2f} cm, "
        f"{100 * spread16:.1f} cm apart (z {p16[:, 2].min():.2f}..{p16[:, 2].max():.2f} m)"
    )
    assert rms16 > 4 * rms32 and spread16 > 0.15 and spread32 < 0.04
    # ... nor does it land on what lasers 0-15 see at that time (its second firing would)
    second = slot >= 16
    k = slot[second] - 16
    p16 = to_xyz(dist[second], az[second], v[k], h[k])
    firsthalf = p[slot < 16]
    sel = np.arange(0, len(p16), 7)
    d16 = nearest(p16[sel], firsthalf, radius=0.05)
    # baseline: lasers 0-15 of one revolution against the others' (a static scene)
    one = np.concatenate([q[3] for q in pts[:1]]) < 16
    rest = np.concatenate([q[0][q[3] < 16] for q in pts[1:]])
    d0 = nearest(pts[0][0][one][::7], rest, radius=0.05)
    print(
        f"within 3 cm of the lasers 0-15 surfaces: 16P slots 16-31 {np.mean(d16 < 0.03):.3f}, "
        f"lasers 0-15 of another revolution {np.mean(d0 < 0.03):.3f}"
    )
    assert np.mean(d0 < 0.03) > 0.9 and np.mean(d16 < 0.03) < 0.5
