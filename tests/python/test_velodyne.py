"""Velodyne VLP-16 (single, dual), HDL-32E and VLP-32C on the real captures in shared/data:
frame counts, points per frame, auto-detection, position packets, nebula's reference clouds,
and bad input crafted from the real packets with pcaptools."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest

import lidarnn
import pcaptools as pt
from conftest import real_file

VELOVIEW16 = "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap"
HDL32 = "velodyne-hdl32e-veloview/monterey-first-100-packets.pcap"
DUAL16 = "velodyne-vlp16-dual-nebula/vlp16_dual_4frames_DERIVED_from_rosbag.pcap"
DUAL16_YAML = "velodyne-vlp16-dual-nebula/VLP16_calibration.yaml"
DUAL16_REF = "velodyne-vlp16-dual-nebula/1673400472138016708_reference.pcd"
VLP32 = "velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap"
VLP32_YAML = "velodyne-vlp32c-nebula/VLP32_calibration.yaml"
VLP32_REF = "velodyne-vlp32c-nebula/1713492677464078412_reference.pcd"
UTILS = [
    "velodyne-vlp16-lidar-utils/velodyne_example.pcap",
    "velodyne-vlp16-lidar-utils/velodyne_vlp16.pcap",
]


def read_frames(rel, **kw):
    s = lidarnn.open(real_file(rel), **kw)
    return s, list(s)


def columns_reached(f):
    return int((f.azimuth_cdeg != 0xFFFF).any(axis=0).sum())


def full(frames, fraction=0.95, of=None):
    """Frames whose firings reach `fraction` of the columns (`of`: the columns a sweep covers)."""
    n = of or frames[0].shape[1]
    return [f for f in frames if columns_reached(f) >= fraction * n]


# ---- frames, points, detection -------------------------------------------------------------


def test_veloview_vlp16_50_frames_at_20hz():
    s, frames = read_frames(VELOVIEW16)
    st = s.stats()
    assert s.sensor == "vlp16"  # model byte 0x21 like the HDL-32E: told apart by slot layout
    assert frames[0].shape == (16, 900)  # 1200 rpm: 0.4 deg per firing
    # 2.52 s = 50.4 revolutions: a partial first frame, 50 whole ones, a 19-column tail
    assert len(frames) == 52 and len(full(frames)) == 50
    pts = [int(f.valid.sum()) for f in full(frames)]
    assert 13_500 <= min(pts) and max(pts) <= 14_000, pts
    # the capture's 367 position packets carry an IP length of 1234 for 554-byte frames: the
    # UDP length (520) fits, so they are read as position packets and the lie is counted
    assert st["data_packets"] == 1902 and st["malformed"] == 0
    assert st["ip_length_mismatch"] == 367 and st["info_packets"] + st["foreign"] == 367
    assert st["no_calibration_default_angles"] == 1
    stamps = np.array([f.meta["stamp_ns"] for f in full(frames)])
    assert np.allclose(np.diff(stamps), 50e6, atol=0.5e6)  # sensor clock, 20 Hz


def test_hdl32e_about_17_frames():
    s, frames = read_frames(HDL32)
    st = s.stats()
    assert s.sensor == "hdl32e"
    assert frames[0].shape == (32, 1800)
    assert len(frames) == 19 and len(full(frames)) == 17  # 706 rpm measured, 720 nominal
    pts = [int(f.valid.sum()) for f in full(frames)]
    assert 47_000 <= min(pts) and max(pts) <= 49_500, pts
    assert st["data_packets"] == 2702 and st["info_packets"] == 299  # position packets, 8308
    assert st["malformed"] == 0 and st["foreign"] == 0


def test_nebula_vlp16_dual_4_frames_with_second_return():
    s, frames = read_frames(DUAL16, calibration_file=str(real_file(DUAL16_YAML)))
    st = s.stats()
    assert s.sensor == "vlp16" and frames[0].shape == (16, 1800)
    whole = full(frames)
    # the last scan of the bag runs one packet past 0 deg: a 5-column tail frame
    assert len(whole) == 4 and len(frames) == 5 and columns_reached(frames[-1]) <= 12
    for f in whole:
        assert f.second is not None and f.second.valid.shape == f.valid.shape
        assert 14_000 <= int(f.valid.sum()) <= 15_000
        assert np.array_equal(f.stamp_ns, f.second.stamp_ns)
    assert st.get("no_calibration_default_angles", 0) == 0


def test_nebula_vlp32c_fov_split():
    yaml = str(real_file(VLP32_YAML))
    # The FOV runs from about 270 through 0 to 90 deg: split in the blind zone (180) and each
    # sweep is one frame; the bag ends one packet into a sixth sweep.
    s, frames = read_frames(VLP32, calibration_file=yaml, split_deg=180)
    assert s.sensor == "vlp32c" and frames[0].shape == (32, 1800)
    fov_columns = 905  # 181 deg at 0.2 deg
    assert len(full(frames, of=fov_columns)) == 5 and len(frames) == 6
    assert columns_reached(frames[-1]) <= 10
    for f in full(frames, of=fov_columns):
        assert 25_000 <= int(f.valid.sum()) <= 26_500
    # split at 0 deg: each frame holds the end of one sweep and the start of the next
    _, at0 = read_frames(VLP32, calibration_file=yaml)
    assert len(at0) == 6
    assert [int(f.valid.sum()) > 20_000 for f in at0] == [False, True, True, True, True, False]


@pytest.mark.parametrize("rel", UTILS)
def test_lidar_utils_one_revolution(rel):
    s, frames = read_frames(rel)
    assert s.sensor == "vlp16" and frames[0].shape == (16, 1800)  # 600 rpm
    # 84 packets = 1.12 revolutions; a split inside the doubly covered sector (both files:
    # about 250-277 deg) leaves one whole revolution between two slivers
    _, at270 = read_frames(rel, split_deg=270)
    assert len(at270) == 3 and len(full(at270, 0.99)) == 1
    assert 15_000 <= int(full(at270, 0.99)[0].valid.sum()) <= 29_000  # 17.8k and 26.2k
    forced, _ = read_frames(rel, sensor="vlp16")
    assert forced.sensor == "vlp16"


def test_time_source_capture():
    _, frames = read_frames(UTILS[1], time_source="capture")
    assert frames[0].stamp_source == "capture"
    assert abs(frames[0].meta["stamp_ns"] - 1415644617383637000) < 2e6  # first pcap record


# ---- reference clouds (nebula) --------------------------------------------------------------


def read_pcd_xyz(path):
    raw = path.read_bytes()
    start = raw.index(b"DATA binary\n") + len(b"DATA binary\n")
    head = raw[:start].decode()
    fields = re.search(r"FIELDS (.*)", head).group(1).split()
    sizes = [int(v) for v in re.search(r"SIZE (.*)", head).group(1).split()]
    types = re.search(r"TYPE (.*)", head).group(1).split()
    n = int(re.search(r"POINTS (\d+)", head).group(1))
    code = {("F", 4): "<f4", ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4"}
    dt = np.dtype([(f, code[(t, s)]) for f, s, t in zip(fields, sizes, types)])
    a = np.frombuffer(raw[start : start + n * dt.itemsize], dt)
    return np.stack([a["x"], a["y"], a["z"]], 1).astype(np.float64)


def nearest(ref, pts, sector_deg=2.0, margin_deg=1.5):
    """Distance from each ref point to its nearest point: brute force per azimuth sector (a
    neighbour within 1 cm of a point >= 0.4 m away lies within 1.5 deg of its azimuth)."""
    az_r = np.degrees(np.arctan2(-ref[:, 1], ref[:, 0])) % 360
    az_p = np.degrees(np.arctan2(-pts[:, 1], pts[:, 0])) % 360
    out = np.full(len(ref), np.inf)
    for lo in np.arange(0, 360, sector_deg):
        ri = np.nonzero((az_r >= lo) & (az_r < lo + sector_deg))[0]
        pi = np.nonzero((az_p - lo + margin_deg) % 360 < sector_deg + 2 * margin_deg)[0]
        if len(ri) and len(pi):
            d2 = ((ref[ri, None, :] - pts[None, pi, :]) ** 2).sum(-1)
            out[ri] = np.sqrt(d2.min(1))
    return out


def cloud(f, xyz=None, second_xyz=None):
    parts = [(f.xyz if xyz is None else xyz)[f.valid]]
    if f.second is not None:
        parts.append((f.second.xyz if second_xyz is None else second_xyz)[f.second.valid])
    return np.concatenate(parts).astype(np.float64)


def test_vlp16_dual_matches_nebula_reference():
    ref = read_pcd_xyz(real_file(DUAL16_REF))
    _, frames = read_frames(DUAL16, calibration_file=str(real_file(DUAL16_YAML)))
    # the reference is the last whole scan (+ the one packet past 0 deg in the tail frame)
    d = nearest(ref, np.concatenate([cloud(frames[3]), cloud(frames[4])]))
    assert (d < 0.01).mean() >= 0.95  # measured 0.956
    # the rest differ by azimuth only: nebula gives the last pair of each dual packet no
    # interpolation (its azimuth_diff there is 0); ours reuses the previous difference (spec)
    r = np.linalg.norm(ref, axis=1)
    assert (d < 0.01 + r * np.radians(0.45)).mean() >= 0.995


def test_vlp32c_matches_nebula_reference():
    ref = read_pcd_xyz(real_file(VLP32_REF))
    _, frames = read_frames(VLP32, calibration_file=str(real_file(VLP32_YAML)), split_deg=180)
    f = frames[0]  # the reference is the bag's first scan
    d = nearest(ref, cloud(f))
    assert (d < 0.01).mean() >= 0.8  # measured 0.824
    # The rest differ by azimuth only: the VLP-32C fires its lasers in pairs, 2.304 us apart
    # (manual; ROS velodyne's timing table), so laser c is Δ·2.304·(c div 2)/55.296 past the
    # block azimuth; the reference's decoder interpolates as if the lasers fired one by one
    # (fitted: twice our offset). That is <= 12.5 cdeg at 600 rpm, under 1 cm within 4 m.
    near = np.linalg.norm(ref, axis=1) < 4.0
    assert (d[near] < 0.01).mean() >= 0.99


# ---- bad input ----------------------------------------------------------------------------


def read_datagrams(path, limit):
    data = path.read_bytes()
    scale = 1 if struct.unpack_from("<I", data)[0] == pt.MAGIC_NANOSECONDS else 1000
    out, off = [], 24
    while off < len(data) and len(out) < limit:
        sec, frac, incl, _ = struct.unpack_from("<IIII", data, off)
        rec = data[off + 16 : off + 16 + incl]
        off += 16 + incl
        ihl = (rec[14] & 0x0F) * 4
        sport, dport, ulen = struct.unpack_from("!HHH", rec, 14 + ihl)
        out.append(
            pt.Datagram(
                payload=rec[14 + ihl + 8 : 14 + ihl + ulen],
                stamp_ns=sec * 10**9 + frac * scale,
                src_port=sport,
                dst_port=dport,
            )
        )
    return out


@pytest.mark.parametrize(
    "rel,sensor,limit", [(VELOVIEW16, "vlp16", 240), (HDL32, "hdl32e", 400), (VLP32, "vlp32c", 200)]
)
def test_bad_input_counted_good_frames_kept(rel, sensor, limit, tmp_path):
    grams = [g for g in read_datagrams(real_file(rel), limit) if len(g.payload) == 1206]
    good = tmp_path / "good.pcap"
    pt.write_pcap(good, grams)
    base = list(lidarnn.open(good))
    k = len(grams) // 2 + 3
    bad = list(grams)
    flag = bytearray(grams[k].payload)
    flag[700:702] = b"\x00\x00"  # block 7's FF EE
    bad[k] = pt.Datagram(bytes(flag), grams[k].stamp_ns, 2368, 2368)
    junk = [
        pt.Datagram(grams[k].payload[:1000], grams[k].stamp_ns, 2368, 2368),  # truncated
        pt.Datagram(grams[k].payload + b"\0\0\0\0", grams[k].stamp_ns, 2368, 2368),  # 1210
        pt.Datagram(bytes([0x11]) * 1206, grams[k].stamp_ns, 2368, 2368),  # foreign
        pt.Datagram(bytes(512), grams[k].stamp_ns, 8308, 8308),
    ]  # position
    bad[k + 1 : k + 1] = junk
    path = tmp_path / "bad.pcap"
    pt.write_pcap(path, bad)
    s = lidarnn.open(path)
    frames = list(s)
    st = s.stats()
    assert s.sensor == sensor
    assert st["velodyne_bad_length"] == 2 and st["malformed"] == 2
    assert st["bad_block_flag"] == 1 and st["foreign"] == 1 and st["info_packets"] == 1
    assert len(frames) == len(base)
    lost = sum(int(b.valid.sum()) - int(f.valid.sum()) for b, f in zip(base, frames))
    assert 0 <= lost <= 5 * 32 * 2  # the 5 blocks behind the broken flag, no more
    kept = sum(np.array_equal(b.raw_distance, f.raw_distance) for b, f in zip(base, frames))
    assert kept >= len(base) - 1
