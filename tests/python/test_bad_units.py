"""One bad unit costs that unit only: a ROS 2 bag message that does not deserialize, a pcap
record header that lies, a pcapng block libpcap refuses, each skipped and counted while the good
data around it is decoded; what cannot be read at all (a bag that is no bag, a calibration for
another model, a rosbags too old) is one clear lidarnn.Error."""

from __future__ import annotations

import json
import os
import sqlite3
import struct
import subprocess
import sys
import tomllib

import pytest

import lidarnn
import pcaptools as pt
from conftest import REPO, real_file
from test_bad_input import read_datagrams, same
from test_sources import _write_robosense_bag

PER_MESSAGE = 58  # 4 messages of about one RS-16 revolution each


@pytest.fixture(scope="module")
def datagrams(tmp_path_factory):
    from lidarnn.sim import simulate

    p = tmp_path_factory.mktemp("units") / "sim.pcap"
    simulate(p, frames=3, seed=21, difop_period_s=0.1, speed_mps=10.0)
    return read_datagrams(p)


def frames_of(path, **kw):
    s = lidarnn.open(path, **kw)
    return list(s), s.stats(), s


def pcap_frames(tmp_path, datagrams, name="ref.pcap"):
    p = tmp_path / name
    pt.write_pcap(p, datagrams)
    return list(lidarnn.open(p))


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "lidarnn", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


# ---- ROS 2 bags ----


def bag_of(tmp_path, datagrams, name="bag"):
    bag = tmp_path / name
    _write_robosense_bag(bag, datagrams, per_message=PER_MESSAGE)
    return bag, next(bag.glob("*.db3"))


def cut_message(db3, message_id):
    with sqlite3.connect(db3) as con:
        con.execute(
            "UPDATE messages SET data = substr(data, 1, length(data) / 2) WHERE id = ?",
            (message_id,),
        )
        assert con.execute("SELECT count(*) FROM messages").fetchone()[0] == 4


@pytest.mark.parametrize("bad", [4, 2])
def test_bag_message_cut_in_half_costs_that_message_only(datagrams, tmp_path, bad):
    bag, db3 = bag_of(tmp_path, datagrams)
    cut_message(db3, bad)
    frames, st, _ = frames_of(bag)
    kept = [d for i, d in enumerate(datagrams) if i // PER_MESSAGE != bad - 1]
    ref = pcap_frames(tmp_path, kept)
    assert st["bag_bad_messages"] == 1 and st["malformed"] >= 1
    assert st["packets"] == len(kept)
    assert len(frames) == len(ref) >= 3
    assert all(same(a, b) for a, b in zip(frames, ref))
    r = run_cli("info", bag, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["warnings"]["bag_bad_messages"] == 1


def test_bag_storage_unreadable_part_way_keeps_what_came_before(datagrams, tmp_path, monkeypatch):
    bag, _ = bag_of(tmp_path, datagrams)
    from rosbags.rosbag2 import Reader

    real = Reader.messages

    def failing(self, *a, **kw):  # a damaged database page under the third message
        for k, m in enumerate(real(self, *a, **kw)):
            if k == 2:
                raise sqlite3.DatabaseError("database disk image is malformed")
            yield m

    monkeypatch.setattr(Reader, "messages", failing)
    frames, st, s = frames_of(bag)
    assert st["truncated_file"] == 1 and st["packets"] == 2 * PER_MESSAGE
    assert "after message 2" in s.info()["truncation"] and "malformed" in s.info()["truncation"]
    ref = pcap_frames(tmp_path, datagrams[: 2 * PER_MESSAGE])
    assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))


def test_mcap_bag_and_its_storage_file(datagrams, tmp_path):
    from rosbags import rosbag2

    if not hasattr(rosbag2, "StoragePlugin"):
        pytest.skip("this rosbags writes no MCAP (it reads it)")
    bag = tmp_path / "mcap_bag"
    _write_robosense_bag(bag, datagrams, per_message=PER_MESSAGE, mcap=True)
    ref = pcap_frames(tmp_path, datagrams)
    for source in (bag, next(bag.glob("*.mcap"))):
        frames, st, _ = frames_of(source)
        assert st["packets"] == len(datagrams) and st["bag_bad_messages"] == 0
        assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))


def _garbage_db3(bag, db3):
    db3.write_bytes(b"SQLite format 3\x00" + bytes(range(256)) * 8)


def _not_sqlite(bag, db3):
    db3.write_bytes(b"this is no database" * 50)


def _bad_yaml(bag, db3):
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n  version: : 5\n")


def _yaml_not_a_map(bag, db3):
    (bag / "metadata.yaml").write_text("- 1\n- 2\n")


def _yaml_missing_keys(bag, db3):
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 5\n")


def _empty_yaml(bag, db3):
    (bag / "metadata.yaml").write_text("")


@pytest.mark.parametrize(
    "damage",
    [_garbage_db3, _not_sqlite, _bad_yaml, _yaml_not_a_map, _yaml_missing_keys, _empty_yaml],
)
def test_unreadable_bag_is_one_line_error(datagrams, tmp_path, damage):
    bag, db3 = bag_of(tmp_path, datagrams[:20])
    damage(bag, db3)
    for source in (bag, db3):
        with pytest.raises(lidarnn.Error, match="cannot read ROS 2 bag") as e:
            lidarnn.open(source)
        assert str(source) in str(e.value) and "\n" not in str(e.value)
    r = run_cli("info", bag)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and str(bag) in lines[0], r.stderr


def test_missing_db3_names_the_file(datagrams, tmp_path):
    bag, db3 = bag_of(tmp_path, datagrams[:20])
    missing = bag / "x.db3"
    with pytest.raises(lidarnn.Error, match=r"x\.db3': no such file"):
        lidarnn.open(missing)
    r = run_cli("info", missing)
    assert r.returncode == 2 and "x.db3" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    lone = tmp_path / "lone" / "y.db3"  # a storage file without the bag's metadata.yaml
    lone.parent.mkdir()
    lone.write_bytes(db3.read_bytes())
    with pytest.raises(lidarnn.Error, match="no metadata.yaml beside it"):
        lidarnn.open(lone)


def test_bag_damaged_database_pages_keep_earlier_messages_or_error_clearly(datagrams, tmp_path):
    """A cut file fails at open; a damaged page under message data stops the storage there
    (sqlite aborts the query: rosbags 0.11 raises apsw's errors, older ones sqlite3's)."""
    bag, db3 = bag_of(tmp_path, datagrams)
    whole = db3.read_bytes()
    page = int.from_bytes(whole[16:18], "big")
    damaged = [whole[: len(whole) * k // 4] for k in (1, 2, 3)]
    for p in range(2, len(whole) // page, 9):
        b = bytearray(whole)
        b[(p - 1) * page : (p - 1) * page + 100] = bytes((i * 37 + 11) % 256 for i in range(100))
        damaged.append(bytes(b))
    stopped = 0
    for data in damaged:
        db3.write_bytes(data)
        try:
            frames, st, s = frames_of(bag)
        except lidarnn.Error as e:
            assert "cannot read ROS 2 bag" in str(e) and "\n" not in str(e)
            continue
        kept = st["packets"]
        assert kept % PER_MESSAGE == 0 and st["truncated_file"] == 1, st
        assert "storage unreadable after message" in s.info()["truncation"]
        ref = pcap_frames(tmp_path, datagrams[:kept])
        assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))
        stopped += 1
    assert stopped >= 3  # the damage part-way was reached, not only open errors


def test_message_type_without_packets_is_clear(datagrams, tmp_path):
    bag, _ = bag_of(tmp_path, datagrams[:20])
    defs = tmp_path / "defs"
    (defs / "robosense_msgs").mkdir(parents=True)
    (defs / "robosense_msgs" / "RobosenseScan.msg").write_text("std_msgs/Header header\nuint32 n\n")
    with pytest.raises(lidarnn.Error, match="no 'packets' list"):
        lidarnn.open(bag, msg_dir=str(defs))


def test_rosbags_version_check(datagrams, tmp_path, monkeypatch):
    from lidarnn import bag as bagmod

    bag, _ = bag_of(tmp_path, datagrams[:20])
    monkeypatch.setattr(bagmod, "_installed_version", lambda pkg: "0.9.23")
    with pytest.raises(
        lidarnn.Error, match=r"needs rosbags>=0\.10\.2; rosbags 0\.9\.23 is installed"
    ):
        lidarnn.open(bag)
    monkeypatch.setattr(bagmod, "_installed_version", lambda pkg: None)
    with pytest.raises(lidarnn.Error, match="not installed"):
        lidarnn.open(bag)
    monkeypatch.setattr(bagmod, "_installed_version", lambda pkg: "0.10.2")
    assert len(list(lidarnn.open(bag))) >= 0


def _floors():
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    return dict(d.split(">=") for d in deps)


def test_declared_rosbags_floor_is_the_one_checked():
    from lidarnn import bag as bagmod

    assert _floors()["rosbags"] == bagmod.MIN_ROSBAGS


@pytest.mark.skipif(
    os.environ.get("LIDARNN_MIN_DEPS") != "1",
    reason="make test-min-deps runs this in a venv of the declared floors",
)
def test_running_on_the_declared_floors():
    from importlib import metadata

    def release(v):  # "1.24" and "1.24.0" are one version
        parts = [int(x) for x in v.split(".")]
        return parts + [0] * (3 - len(parts))

    for pkg, floor in _floors().items():
        assert release(metadata.version(pkg)) == release(floor), pkg


# ---- pcap: a record header that lies ----


def record_offsets(data: bytes):
    off, out = 24, []
    while off + 16 <= len(data):
        out.append(off)
        off += 16 + struct.unpack_from("<I", data, off + 8)[0]
    return out


@pytest.fixture(scope="module")
def long_stream(tmp_path_factory):
    from lidarnn.sim import simulate

    p = tmp_path_factory.mktemp("units") / "long.pcap"
    simulate(p, frames=8, seed=9, difop_period_s=0.1)
    d = read_datagrams(p)
    ref = tmp_path_factory.mktemp("units") / "good.pcap"
    pt.write_pcap(ref, d)
    return d, ref.read_bytes(), list(lidarnn.open(ref))


def untouched(frames, ref, stamp_ns):
    """Every frame but the one holding `stamp_ns` is identical; their counts match."""
    assert len(frames) == len(ref)
    hit = [i for i, f in enumerate(ref) if f.meta["stamp_ns"] <= stamp_ns <= f.meta["end_stamp_ns"]]
    assert len(hit) <= 1
    for i, (a, b) in enumerate(zip(frames, ref)):
        if i not in hit:
            assert same(a, b), i


@pytest.mark.parametrize("claim", [300_000, 70_000])
def test_pcap_record_header_claiming_too_much_is_skipped(long_stream, tmp_path, claim):
    d, good, ref = long_stream
    offs = record_offsets(good)
    assert len(offs) > 400
    k = 200  # record 201
    bad = bytearray(good)
    struct.pack_into("<I", bad, offs[k] + 8, claim)
    p = tmp_path / "lying.pcap"
    p.write_bytes(bytes(bad))
    frames, st, _ = frames_of(p)
    assert st["truncated_file"] == 0
    assert st["capture_resyncs"] == 1
    assert st["capture_skipped_bytes"] == offs[k + 1] - offs[k]  # that record, no more
    assert st["records"] == len(offs) - 1
    untouched(frames, ref, d[k].stamp_ns)
    r = run_cli("info", p, "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["warnings"]["capture_resyncs"] == 1


def test_pcap_junk_between_records_loses_nothing(long_stream, tmp_path):
    d, good, ref = long_stream
    offs = record_offsets(good)
    junk = bytes((i * 97 + 13) % 256 for i in range(37))
    p = tmp_path / "junk.pcap"
    p.write_bytes(good[: offs[300]] + junk + good[offs[300] :])
    frames, st, _ = frames_of(p)
    assert st["capture_resyncs"] == 1 and st["capture_skipped_bytes"] == 37
    assert st["records"] == len(offs) and st["truncated_file"] == 0
    assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))


def test_pcap_several_damaged_headers_and_a_cut_end(long_stream, tmp_path):
    d, good, ref = long_stream
    offs = record_offsets(good)
    bad = bytearray(good)
    for k in (10, 150, 151, 400):
        struct.pack_into("<I", bad, offs[k] + 4, 0xFFFFFFFF)  # sub-second field out of range
        struct.pack_into("<I", bad, offs[k] + 8, 0x7FFFFFFF)
    p = tmp_path / "many.pcap"
    p.write_bytes(bytes(bad[: offs[-1] + 20]))  # and the last record cut
    frames, st, _ = frames_of(p)
    assert st["records"] == len(offs) - 5
    assert st["capture_resyncs"] == 3  # 150 and 151 are skipped in one go
    assert st["truncated_file"] == 1
    assert len(frames) >= len(ref) - 1


# ---- pcapng: interfaces libpcap refuses, damaged blocks ----


@pytest.mark.parametrize(
    "second",
    [
        (pt.LINKTYPE_ETHERNET, 262144, 6),  # other snaplen
        (pt.LINKTYPE_LINUX_SLL, 65535, 9),  # other link type
        (pt.LINKTYPE_RAW, 1500, 3),
    ],
)
def test_pcapng_interfaces_of_different_snaplen_or_link_type(long_stream, tmp_path, second):
    d, _, ref = long_stream
    p = tmp_path / "two.pcapng"
    pt.write_pcapng_interfaces(
        p, [(pt.LINKTYPE_ETHERNET, 65535, 9), second], [(i % 2, x) for i, x in enumerate(d)]
    )
    frames, st, _ = frames_of(p)
    assert st["truncated_file"] == 0 and st["records"] == len(d)
    assert st["pcapng_fallback"] == 1
    assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))


def test_pcapng_second_interface_mid_file(long_stream, tmp_path):
    """libpcap reads the first packets, then refuses the late interface: nothing is lost."""
    d, _, ref = long_stream
    p = tmp_path / "late.pcapng"
    pt.write_pcapng_interfaces(p, [(pt.LINKTYPE_ETHERNET, 65535, 9)], [(0, x) for x in d[:100]])
    tail = tmp_path / "tail.pcapng"
    pt.write_pcapng_interfaces(
        tail,
        [(pt.LINKTYPE_ETHERNET, 65535, 9), (pt.LINKTYPE_ETHERNET, 9000, 9)],
        [(1, x) for x in d[100:]],
    )
    blocks = tail.read_bytes()
    shb_len = struct.unpack_from("<I", blocks, 4)[0]
    idb_len = struct.unpack_from("<I", blocks, shb_len + 4)[0]
    # the second IDB and its packets appended after the first section's packets
    p.write_bytes(p.read_bytes() + blocks[shb_len + idb_len :])
    frames, st, _ = frames_of(p)
    assert st["records"] == len(d) and st["pcapng_fallback"] == 1
    assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))


def test_pcapng_damaged_block_is_skipped(long_stream, tmp_path):
    d, _, ref = long_stream
    p = tmp_path / "bad.pcapng"
    pt.write_pcapng(p, d)
    data = bytearray(p.read_bytes())
    off, k = 0, 0
    while k < 2 + 250:  # SHB, IDB, then 250 packet blocks
        off += struct.unpack_from("<I", data, off + 4)[0]
        k += 1
    length = struct.unpack_from("<I", data, off + 4)[0]
    struct.pack_into("<I", data, off + 4, 0x00FFFFF0)  # packet 251 claims 16 MB
    p.write_bytes(bytes(data))
    frames, st, _ = frames_of(p)
    assert st["capture_resyncs"] == 1 and st["capture_skipped_bytes"] == length
    assert st["records"] == len(d) - 1 and st["truncated_file"] == 0
    untouched(frames, ref, d[250].stamp_ns)


# ---- calibration for another model ----


def test_vlp32c_yaml_on_a_vlp16_is_an_error():
    pcap = real_file("velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap")
    yaml = real_file("velodyne-vlp32c-nebula/VLP32_calibration.yaml")
    with pytest.raises(lidarnn.Error, match="a calibration for 32 lasers, the vlp16 has 16"):
        list(lidarnn.open(pcap, calibration_file=str(yaml)))
    r = run_cli("info", pcap, "--calibration-file", yaml)
    assert r.returncode == 2 and "32 lasers" in r.stderr, r.stderr


def test_vlp32c_yaml_on_an_hdl32e_is_an_error():
    pcap = real_file("velodyne-hdl32e-veloview/monterey-first-100-packets.pcap")
    yaml = real_file("velodyne-vlp32c-nebula/VLP32_calibration.yaml")
    with pytest.raises(
        lidarnn.Error, match="laser 0 at -25.00 deg, the hdl32e's laser 0 at -30.67"
    ):
        list(lidarnn.open(pcap, calibration_file=str(yaml)))


def test_own_yaml_still_accepted():
    pcap = real_file("velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap")
    yaml = real_file("velodyne-vlp32c-nebula/VLP32_calibration.yaml")
    s = lidarnn.open(pcap, calibration_file=str(yaml))
    assert len(list(s)) >= 5 and s.stats().get("no_calibration_default_angles", 0) == 0
