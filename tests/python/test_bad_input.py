"""Bad input: a clear error (what and where) or a counted warning, never a crash, and every good
frame kept. Captures are crafted with pcaptools from a simulated RS-16 stream."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest

import lidarnn
import pcaptools as pt


def read_datagrams(path):
    """The simulator writes classic pcap, ns stamps, Ethernet + IPv4 (20 bytes) + UDP."""
    data = path.read_bytes()
    out, off = [], 24
    while off < len(data):
        sec, nsec, incl, _ = struct.unpack_from("<IIII", data, off)
        rec = data[off + 16 : off + 16 + incl]
        off += 16 + incl
        sport, dport = struct.unpack_from("!HH", rec, 34)
        out.append(
            pt.Datagram(
                payload=rec[42:], stamp_ns=sec * 10**9 + nsec, src_port=sport, dst_port=dport
            )
        )
    return out


@pytest.fixture(scope="module")
def stream(tmp_path_factory):
    from lidarnn.sim import simulate

    p = tmp_path_factory.mktemp("bad") / "base.pcap"
    simulate(p, frames=3, seed=5, difop_period_s=0.05)
    return read_datagrams(p)


def frames_of(path, **kw):
    s = lidarnn.open(path, **kw)
    return list(s), s.stats()


def same(a, b):
    return (
        a.shape == b.shape
        and np.array_equal(a.valid, b.valid)
        and np.array_equal(a.raw_distance, b.raw_distance)
        and np.array_equal(a.stamp_ns, b.stamp_ns)
        and np.allclose(a.xyz[a.valid], b.xyz[b.valid], atol=0, rtol=0)
    )


@pytest.fixture(scope="module")
def baseline(stream, tmp_path_factory):
    p = tmp_path_factory.mktemp("bad") / "good.pcap"
    pt.write_pcap(p, stream)
    frames, st = frames_of(p)
    assert len(frames) >= 3 and st["malformed"] == 0 and st["foreign"] == 0
    return frames


def is_msop(d):
    return d.dst_port == 6699


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "lidarnn", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    "linktype,vlan",
    [
        (pt.LINKTYPE_ETHERNET, 42),
        (pt.LINKTYPE_LINUX_SLL, None),
        (pt.LINKTYPE_LINUX_SLL2, None),
        (pt.LINKTYPE_RAW, None),
    ],
)
def test_link_layers_give_identical_frames(stream, baseline, tmp_path, linktype, vlan):
    p = tmp_path / "x.pcap"
    pt.write_pcap(p, stream, linktype=linktype, vlan_id=vlan, nanoseconds=False)
    frames, _ = frames_of(p)
    assert len(frames) == len(baseline)
    assert all(same(a, b) for a, b in zip(frames, baseline))


def test_pcapng(stream, baseline, tmp_path):
    p = tmp_path / "x.pcapng"
    pt.write_pcapng(p, stream)
    frames, _ = frames_of(p)
    assert all(same(a, b) for a, b in zip(frames, baseline)) and len(frames) == len(baseline)


def test_user_and_tail_layers(stream, baseline, tmp_path):
    wrapped = [
        pt.Datagram(b"\xab" * 16 + d.payload + b"\xcd" * 4, d.stamp_ns, d.src_port, d.dst_port)
        for d in stream
    ]
    p = tmp_path / "layers.pcap"
    pt.write_pcap(p, wrapped)
    frames, st = frames_of(p, user_layer_bytes=16, tail_layer_bytes=4)
    assert all(same(a, b) for a, b in zip(frames, baseline)) and len(frames) == len(baseline)
    # without the option the packets are not RS-16 packets: counted, no frames, no crash
    frames, st = frames_of(p)
    assert frames == [] and st["foreign"] == len(stream)


def test_truncated_file_keeps_earlier_frames(stream, baseline, tmp_path):
    p = tmp_path / "cut.pcap"
    pt.write_pcap(p, stream)
    data = p.read_bytes()
    p.write_bytes(data[: int(len(data) * 0.8) + 7])  # ends inside a record
    frames, st = frames_of(p)
    assert st["truncated_file"] == 1
    assert len(frames) >= 2
    for a, b in zip(frames[:-1], baseline):  # all complete frames identical
        assert same(a, b)
    r = run_cli("info", p, "--json")
    assert r.returncode == 0 and '"truncated_file": 1' in r.stdout


def test_not_a_capture_is_a_clear_error(tmp_path):
    p = tmp_path / "bad.pcap"
    p.write_bytes(b"this is not a capture at all" * 10)
    with pytest.raises(lidarnn.Error, match="bad.pcap"):
        lidarnn.open(p)
    r = run_cli("info", p)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.pcap" in lines[0] and "error" in lines[0]
    r = run_cli("info", tmp_path / "missing.pcap")
    assert r.returncode == 2 and "missing.pcap" in r.stderr


def test_unknown_link_type_is_a_clear_error(stream, tmp_path):
    p = tmp_path / "user0.pcap"
    pt.write_pcap_frames(p, [(0, b"\x00" * 60)], linktype=147)
    with pytest.raises(lidarnn.Error, match="link type"):
        lidarnn.open(p)


def test_wrong_payload_length_and_foreign_traffic(stream, baseline, tmp_path):
    bad = list(stream)
    k = 40
    bad[k] = pt.Datagram(bad[k].payload[:1000], bad[k].stamp_ns, 6699, 6699)  # cut MSOP
    noise = [
        pt.Datagram(b"\x01" * 300, stream[5].stamp_ns, 5000, 6699),  # junk on 6699
        pt.Datagram(b"hello", stream[6].stamp_ns, 1234, 53),
    ]  # another port
    p = tmp_path / "mixed.pcap"
    pt.write_pcap(p, bad[:7] + noise + bad[7:])
    frames, st = frames_of(p)
    assert st["malformed"] == 1 and st["msop_bad_length"] == 1
    assert st["foreign"] == 2
    assert len(frames) == len(baseline)
    k_frame = [
        i
        for i, f in enumerate(baseline)
        if f.meta["stamp_ns"] <= stream[k].stamp_ns <= f.meta["end_stamp_ns"]
    ]
    for i, (a, b) in enumerate(zip(frames, baseline)):
        if i not in k_frame:
            assert same(a, b)
    assert frames[k_frame[0]].meta["gap_firings"] >= 23  # the lost packet leaves a gap
    assert st["dropped"] == 1


def test_missing_difop_uses_defaults_with_warning(stream, baseline, tmp_path):
    p = tmp_path / "nodifop.pcap"
    pt.write_pcap(p, [d for d in stream if is_msop(d)])
    frames, st = frames_of(p)
    assert st["no_calibration_default_angles"] == 1
    assert len(frames) == len(baseline)
    assert frames[0].calibration["source"] == "default"
    assert all(np.array_equal(a.raw_distance, b.raw_distance) for a, b in zip(frames, baseline))


def test_missing_difop_with_vendor_file(stream, baseline, tmp_path):
    from conftest import real_file

    csv = real_file("robosense-rs16-calibration/angle.csv")
    p = tmp_path / "nodifop.pcap"
    pt.write_pcap(p, [d for d in stream if is_msop(d)])
    frames, st = frames_of(p, calibration_file=str(csv))
    # the simulator uses the same factory angles: identical frames
    assert all(same(a, b) for a, b in zip(frames, baseline)) and len(frames) == len(baseline)
    assert frames[0].calibration["source"].startswith("file:")


def test_late_difop_loses_no_frame(stream, baseline, tmp_path):
    msop = [d for d in stream if is_msop(d)]
    difop = next(d for d in stream if not is_msop(d))
    late = msop[:500] + [difop] + msop[500:]  # like the real Helios capture (543 of 751)
    p = tmp_path / "late.pcap"
    pt.write_pcap(p, late)
    frames, st = frames_of(p)
    assert len(frames) == len(baseline)
    assert all(same(a, b) for a, b in zip(frames, baseline))
    assert frames[0].calibration["source"] == "difop"


def test_duplicate_and_reordered_packets(stream, baseline, tmp_path):
    s = list(stream)
    i = next(j for j in range(100, len(s)) if is_msop(s[j]) and is_msop(s[j + 1]))
    s.insert(i + 1, s[i])  # duplicate
    s[i + 10], s[i + 11] = s[i + 11], s[i + 10]  # swap two neighbours
    p = tmp_path / "dup.pcap"
    pt.write_pcap(p, s)
    frames, st = frames_of(p)
    assert st["duplicate_firings"] == 24
    assert st["reordered_firings"] > 0
    assert len(frames) == len(baseline)
    assert all(same(a, b) for a, b in zip(frames, baseline))  # data lands in its own columns


def test_azimuth_jump_and_zero_distances(stream, baseline, tmp_path):
    s = [pt.Datagram(d.payload, d.stamp_ns, d.src_port, d.dst_port) for d in stream]
    msop_idx = [j for j, d in enumerate(s) if is_msop(d)]
    # zero every distance of one packet: cells stay in place, invalid
    j0 = msop_idx[30]
    b = bytearray(s[j0].payload)
    for blk in range(12):
        for slot in range(32):
            o = 42 + 100 * blk + 4 + 3 * slot
            b[o : o + 2] = b"\x00\x00"
    s[j0] = pt.Datagram(bytes(b), s[j0].stamp_ns, 6699, 6699)
    # drop 20 packets: an azimuth jump of ~19 degrees
    gone = set(msop_idx[200:220])
    p = tmp_path / "jump.pcap"
    pt.write_pcap(p, [d for j, d in enumerate(s) if j not in gone])
    frames, st = frames_of(p)
    assert len(frames) == len(baseline)
    assert st["dropped"] == 20
    f = frames[0]
    assert f.shape == baseline[0].shape
    # the zeroed packet: its cells are invalid but still stamped (a firing reached them)
    zero_cells = (f.raw_distance == 0) & (f.stamp_ns != 0)
    assert zero_cells.sum() >= 24 * 16
    # no valid cell moved: every valid cell of the damaged frames is valid in the baseline, same data
    for a, b in zip(frames, baseline):
        assert np.array_equal(a.raw_distance[a.valid], b.raw_distance[a.valid])


def test_time_going_backwards_is_kept(stream, baseline, tmp_path):
    s = list(stream)
    # capture stamps going backwards do not matter: sensor time is used
    s = [pt.Datagram(d.payload, 10**18 - j * 1000, d.src_port, d.dst_port) for j, d in enumerate(s)]
    p = tmp_path / "back.pcap"
    pt.write_pcap(p, s)
    frames, _ = frames_of(p)
    assert all(same(a, b) for a, b in zip(frames, baseline)) and len(frames) == len(baseline)


def test_bad_options_are_clear(stream, tmp_path):
    p = tmp_path / "g.pcap"
    pt.write_pcap(p, stream[:50])
    with pytest.raises(TypeError, match="unknown option"):
        lidarnn.open(p, nonsense=1)
    with pytest.raises(lidarnn.Error, match="unknown sensor"):
        lidarnn.open(p, sensor="xyz")
    with pytest.raises(lidarnn.Error, match="time_source"):
        lidarnn.open(p, time_source="gps")
