"""ROS 2 bags of sensor_msgs/msg/PointCloud2 (lidarnn.pointcloud2): every driver layout both
storages round-trip exactly; byte order, organized clouds, point and row padding; topic choice;
bad messages and damaged storage cost only themselves; the real packet bag has no clouds."""

from __future__ import annotations

import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest

import lidarnn
from conftest import real_file

from lidarnn.pointcloud2 import (
    LAYOUT_POINT_STEPS,
    LAYOUTS,
    CloudBag,
    bag_topics,
    cloud_message,
    decode_pointcloud2,
    has_clouds,
    write_bag,
    write_cloud_bag,
)


def _writes_mcap() -> bool:
    from rosbags import rosbag2

    return hasattr(rosbag2, "StoragePlugin")  # rosbags >= 0.11 writes MCAP; older ones read it


STORAGES = [
    "sqlite3",
    pytest.param(
        "mcap", marks=pytest.mark.skipif(not _writes_mcap(), reason="this rosbags writes no MCAP")
    ),
]
T0_NS = 1_700_000_000_123_456_789
_NUMPY = {
    1: np.int8,
    2: np.uint8,
    3: np.int16,
    4: np.uint16,
    5: np.int32,
    6: np.uint32,
    7: np.float32,
    8: np.float64,
}


def random_cloud(rng, layout, n):
    """xyz and every non-xyz field of the layout, random over each type's range."""
    xyz = rng.uniform(-80, 80, (n, 3)).astype(np.float32)
    fields = {}
    for name, datatype, _ in LAYOUTS[layout]:
        if name in "xyz":
            continue
        t = _NUMPY[datatype]
        fields[name] = (
            rng.normal(0, 1e3, n).astype(t)
            if np.issubdtype(t, np.floating)
            else rng.integers(np.iinfo(t).min, np.iinfo(t).max, n, dtype=t, endpoint=True)
        )
    return xyz, fields


def clouds_of(rng, layout, sizes):
    return [
        (T0_NS + k * 100_000_000 + 7, *random_cloud(rng, layout, n)) for k, n in enumerate(sizes)
    ]


def assert_same(got, want, topic="/points"):
    assert len(got) == len(want)
    for c, (stamp_ns, xyz, fields) in zip(got, want):
        assert c.stamp_ns == stamp_ns and c.name == f"{topic}@{stamp_ns}"
        assert c.xyz.dtype == np.float32 and c.xyz.shape == xyz.shape
        np.testing.assert_array_equal(c.xyz, xyz)
        assert set(c.fields) == set(fields)
        for name, values in fields.items():
            assert c.fields[name].dtype == values.dtype and c.fields[name].dtype.isnative, name
            np.testing.assert_array_equal(c.fields[name], values, err_msg=name)


def read(source, **kw):
    bag = CloudBag(source, **kw)
    return list(bag), bag


def raw_messages(bag_dir):
    """The stored PointCloud2 messages, deserialized by rosbags itself."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(bag_dir) as r:
        return [ts.deserialize_cdr(raw, c.msgtype) for c, _, raw in r.messages()]


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_driver_layouts_round_trip(tmp_path, layout, storage):
    rng = np.random.default_rng(sorted(LAYOUTS).index(layout) + 10 * (storage == "mcap"))
    want = clouds_of(rng, layout, [300, 1, 257])
    bag = tmp_path / "bag"
    write_cloud_bag(bag, want, layout=layout, storage=storage)
    # the bag holds the driver's layout: its fields at their offsets, its point_step
    msg = raw_messages(bag)[0]
    assert [(f.name, f.datatype, f.offset, f.count) for f in msg.fields] == [
        (n, d, o, 1) for n, d, o in LAYOUTS[layout]
    ]
    assert msg.point_step == LAYOUT_POINT_STEPS[layout] and msg.row_step == 300 * msg.point_step
    assert not msg.is_bigendian and msg.header.frame_id == "lidar"
    ext = {"sqlite3": "*.db3", "mcap": "*.mcap"}[storage]
    for source in (bag, next(bag.glob(ext))):  # the folder or its storage file
        got, b = read(source)
        assert_same(got, want)
        assert b.counters == {"bag_bad_messages": 0, "truncated_file": 0} and b.truncation == ""
        assert b.topic == "/points" and b.msgtype == "sensor_msgs/msg/PointCloud2"
        assert all(c.height == 1 and c.width == len(c.xyz) for c in got)
        assert "/points" in b.describe() and "3 messages" in b.describe()
    assert bag_topics(bag) == [("/points", "sensor_msgs/msg/PointCloud2", 3)]
    assert has_clouds(bag) and has_clouds(bag, "/points") and not has_clouds(bag, "/other")


def test_layout_point_steps_match_the_packed_fields():
    for layout, spec in LAYOUTS.items():
        end = max(o + np.dtype(_NUMPY[d]).itemsize for _, d, o in spec)
        # addPointField packs (velodyne, rslidar, hesai); PCL's 16-aligned struct (ouster) is 48
        assert LAYOUT_POINT_STEPS[layout] == (48 if layout == "ouster" else end), layout
        assert [n for n, _, _ in spec][:3] == ["x", "y", "z"]


@pytest.mark.parametrize("storage", STORAGES)
def test_big_endian_cloud(tmp_path, storage):
    rng = np.random.default_rng(3)
    want = clouds_of(rng, "ouster", [200, 64])
    write_cloud_bag(tmp_path / "bag", want, layout="ouster", storage=storage, bigendian=True)
    msg = raw_messages(tmp_path / "bag")[0]
    assert msg.is_bigendian
    # the data really is big-endian: the first point's x and ring as stored
    assert bytes(msg.data[0:4]) == struct.pack(">f", want[0][1][0, 0])
    assert bytes(msg.data[26:28]) == struct.pack(">H", want[0][2]["ring"][0])
    got, _ = read(tmp_path / "bag")
    assert_same(got, want)


@pytest.mark.parametrize("storage", STORAGES)
def test_organized_cloud_is_flat_row_major(tmp_path, storage):
    rng = np.random.default_rng(4)
    rows, cols = 16, 90
    want = clouds_of(rng, "ouster", [rows * cols] * 2)
    for _, _, f in want:  # ring = row, as an organized Ouster cloud has it
        f["ring"] = np.repeat(np.arange(rows, dtype=np.uint16), cols)
    write_cloud_bag(tmp_path / "bag", want, layout="ouster", storage=storage, height=rows)
    msg = raw_messages(tmp_path / "bag")[0]
    assert (msg.height, msg.width, msg.row_step) == (rows, cols, cols * 48)
    got, _ = read(tmp_path / "bag")
    assert_same(got, want)
    assert all((c.height, c.width) == (rows, cols) for c in got)
    np.testing.assert_array_equal(got[0].fields["ring"].reshape(rows, cols)[:, 0], np.arange(rows))
    with pytest.raises(lidarnn.Error, match="do not make 16 rows"):
        write_cloud_bag(tmp_path / "odd", [(T0_NS, want[0][1][:-1], {})], height=rows)


def test_point_step_padding_is_skipped(tmp_path):
    rng = np.random.default_rng(5)
    want = clouds_of(rng, "velodyne", [123, 50])
    write_cloud_bag(tmp_path / "bag", want, layout="velodyne", point_step=32)
    msg = raw_messages(tmp_path / "bag")[0]
    assert msg.point_step == 32 and msg.row_step == 123 * 32 and len(msg.data) == 123 * 32
    assert_same(read(tmp_path / "bag")[0], want)
    with pytest.raises(lidarnn.Error, match="smaller than the layout"):
        write_cloud_bag(tmp_path / "short", want, layout="velodyne", point_step=20)


@pytest.mark.parametrize("storage", STORAGES)
def test_row_step_past_the_points_is_skipped(tmp_path, storage):
    """row_step > width * point_step: each row ends in padding, here filled with junk so that
    reading it as points would show."""
    rng = np.random.default_rng(6)
    rows, cols, row_step = 4, 25, 25 * 26 + 13
    want = clouds_of(rng, "rslidar", [rows * cols] * 3)
    msgs = []
    for stamp_ns, xyz, fields in want:
        m = cloud_message(stamp_ns, xyz, fields, layout="rslidar", height=rows, row_step=row_step)
        data = m.data.reshape(rows, row_step)
        data[:, cols * 26 :] = 0xAB
        msgs.append(("/points", stamp_ns, m))
    write_bag(tmp_path / "bag", msgs, storage=storage)
    stored = raw_messages(tmp_path / "bag")[0]
    assert stored.row_step == row_step and len(stored.data) == rows * row_step
    got, _ = read(tmp_path / "bag")
    assert_same(got, want)


def test_bag_without_clouds_lists_its_topics(tmp_path):
    from rosbags.typesys import Stores, get_typestore

    String = get_typestore(Stores.ROS2_HUMBLE).types["std_msgs/msg/String"]
    write_bag(tmp_path / "bag", [("/chatter", T0_NS + k, String(data=f"m{k}")) for k in range(3)])
    assert bag_topics(tmp_path / "bag") == [("/chatter", "std_msgs/msg/String", 3)]
    assert not has_clouds(tmp_path / "bag")
    with pytest.raises(lidarnn.Error, match="no sensor_msgs/msg/PointCloud2 topic") as e:
        CloudBag(tmp_path / "bag")
    assert "/chatter" in str(e.value) and "std_msgs/msg/String" in str(e.value)
    with pytest.raises(lidarnn.Error, match="is std_msgs/msg/String, not sensor_msgs"):
        CloudBag(tmp_path / "bag", topic="/chatter")


def test_topic_choice_among_cloud_topics(tmp_path):
    rng = np.random.default_rng(7)
    a, b, c = (clouds_of(rng, "velodyne", [40] * k) for k in (2, 3, 3))
    from rosbags.typesys import Stores, get_typestore

    String = get_typestore(Stores.ROS2_HUMBLE).types["std_msgs/msg/String"]
    msgs = [
        (topic, s, cloud_message(s, xyz, f))
        for topic, clouds in (("/a", a), ("/c", c), ("/b", b))
        for s, xyz, f in clouds
    ]
    msgs += [("/log", T0_NS + k, String(data="x")) for k in range(9)]
    write_bag(tmp_path / "bag", sorted(msgs, key=lambda m: m[1]))
    assert sorted(bag_topics(tmp_path / "bag")) == [
        ("/a", "sensor_msgs/msg/PointCloud2", 2),
        ("/b", "sensor_msgs/msg/PointCloud2", 3),
        ("/c", "sensor_msgs/msg/PointCloud2", 3),
        ("/log", "std_msgs/msg/String", 9),
    ]
    got, bag = read(tmp_path / "bag")  # most messages: /b and /c tie, /b is first by name
    assert bag.topic == "/b"
    assert_same(got, b, topic="/b")
    for topic, want in (("/a", a), ("/c", c)):
        got, bag = read(tmp_path / "bag", topic=topic)
        assert bag.topic == topic
        assert_same(got, want, topic=topic)
    with pytest.raises(lidarnn.Error, match="no topic '/nope'") as e:
        CloudBag(tmp_path / "bag", topic="/nope")
    assert "/log" in str(e.value)


def _cut_data(m):
    m.data = m.data[:-7]


def _offset_past_point_step(m):
    m.fields[4].offset = m.point_step - 1


def _point_step_under_fields(m):
    m.point_step = 20
    m.row_step = m.width * 20


def _unknown_datatype(m):
    m.fields[3].datatype = 9


def _no_z(m):
    m.fields[2].name = "w"


def _row_step_under_width(m):
    m.row_step = m.width * m.point_step - 1


BAD_LAYOUTS = {
    _cut_data: "less than row_step",
    _offset_past_point_step: "past point_step",
    _point_step_under_fields: "past point_step",
    _unknown_datatype: "unknown datatype 9",
    _no_z: "no field 'z'",
    _row_step_under_width: "less than width",
}


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("damage", list(BAD_LAYOUTS), ids=lambda d: d.__name__.strip("_"))
def test_inconsistent_message_costs_that_message_only(tmp_path, storage, damage):
    rng = np.random.default_rng(8)
    want = clouds_of(rng, "velodyne", [60, 61, 62, 63])
    msgs = [("/points", s, cloud_message(s, xyz, f)) for s, xyz, f in want]
    damage(msgs[2][2])
    with pytest.raises(lidarnn.Error, match=BAD_LAYOUTS[damage]):
        decode_pointcloud2(msgs[2][2])
    write_bag(tmp_path / "bag", msgs, storage=storage)
    got, bag = read(tmp_path / "bag")
    assert bag.counters == {"bag_bad_messages": 1, "truncated_file": 0}
    assert bag.bad_message.startswith("message 3: ") and BAD_LAYOUTS[damage] in bag.bad_message
    assert_same(got, want[:2] + want[3:])


def test_message_that_does_not_deserialize_is_counted(tmp_path):
    rng = np.random.default_rng(9)
    want = clouds_of(rng, "hesai", [30, 31, 32])
    write_cloud_bag(tmp_path / "bag", want, layout="hesai")
    with sqlite3.connect(next((tmp_path / "bag").glob("*.db3"))) as con:
        con.execute("UPDATE messages SET data = substr(data, 1, 40) WHERE id = 2")
    got, bag = read(tmp_path / "bag")
    assert bag.counters == {"bag_bad_messages": 1, "truncated_file": 0}
    assert_same(got, [want[0], want[2]])


def test_nan_points_are_kept(tmp_path):
    rng = np.random.default_rng(10)
    want = clouds_of(rng, "rslidar", [16 * 20])
    want[0][1][20:40] = np.nan  # one whole row of an organized cloud: no returns
    write_cloud_bag(tmp_path / "bag", want, layout="rslidar", height=16)
    assert not raw_messages(tmp_path / "bag")[0].is_dense
    (c,), _ = read(tmp_path / "bag")
    assert np.isnan(c.xyz[20:40]).all() and np.isfinite(np.delete(c.xyz, range(20, 40), 0)).all()
    assert_same([c], want)


def test_cloud_over_the_memory_bound_is_refused():
    rng = np.random.default_rng(11)
    m = cloud_message(T0_NS, *random_cloud(rng, "velodyne", 10))
    m.width, m.row_step = 1 << 30, (1 << 30) * m.point_step
    with pytest.raises(lidarnn.Error, match="MAX_ARRAY_BYTES"):
        decode_pointcloud2(m)


def test_random_layout_damage_is_an_error_or_a_consistent_cloud():
    """Header values set to edge cases (0, 1, just under/over the point, 2**31, 2**32 - 1) and
    cut data: each decode gives a cloud of height * width points or lidarnn.Error, no other
    exception."""
    import copy

    rng = np.random.default_rng(14)
    base = cloud_message(T0_NS, *random_cloud(rng, "ouster", 24), layout="ouster", height=4)
    edges = [0, 1, 2, 4, 8, 9, 16, 47, 48, 49, 255, 1 << 16, (1 << 31) - 1, 1 << 31, (1 << 32) - 1]
    decoded = 0
    for _ in range(400):
        m = copy.deepcopy(base)
        for _ in range(rng.integers(1, 4)):
            what, v = rng.integers(0, 8), int(rng.choice(edges))
            f = m.fields[rng.integers(len(m.fields))]
            if what < 4:
                setattr(m, ("height", "width", "point_step", "row_step")[what], v)
            elif what < 7:
                setattr(f, ("offset", "datatype", "count")[what - 4], v % 256 if what == 5 else v)
            else:
                m.data = m.data[: rng.integers(0, len(m.data) + 1)]
        try:
            c = decode_pointcloud2(m)
        except lidarnn.Error:
            continue
        decoded += 1
        assert c.xyz.shape == (c.height * c.width, 3)
        assert all(len(v) == c.height * c.width for v in c.fields.values())
    assert 0 < decoded < 400


def test_empty_and_count_fields():
    m = cloud_message(T0_NS, np.zeros((0, 3), np.float32))
    c = decode_pointcloud2(m)
    assert c.xyz.shape == (0, 3) and c.fields["ring"].shape == (0,)
    assert c.name == f"PointCloud2@{T0_NS}"
    # a field of count 3, and PCL's "_" padding field, in a hand-built message
    m = cloud_message(T0_NS, np.arange(12, dtype=np.float32).reshape(4, 3), point_step=32)
    m.fields[5].datatype, m.fields[5].count = 2, 3  # "time" as 3 uint8 at offset 18
    m.fields.append(type(m.fields[0])(name="_", offset=21, datatype=2, count=11))
    m.data.reshape(4, 32)[:, 18:21] = np.arange(12, dtype=np.uint8).reshape(4, 3)
    c = decode_pointcloud2(m)
    assert c.fields["time"].shape == (4, 3) and "_" not in c.fields
    np.testing.assert_array_equal(c.fields["time"], np.arange(12).reshape(4, 3))


def _chunk_offsets(mcap: bytes) -> list[int]:
    """Offsets of the top-level Chunk records (opcode 0x06) of an MCAP file."""
    pos, chunks = 8, []
    while pos + 9 <= len(mcap):
        op, length = mcap[pos], struct.unpack_from("<Q", mcap, pos + 1)[0]
        if op == 0x06:
            chunks.append(pos)
        pos += 9 + length
    return chunks


def test_damaged_mcap_chunk_keeps_the_clouds_before(tmp_path):
    """rosbags closes an MCAP chunk past 1 MiB: clouds of 1.1 MB sit one per chunk. A message
    record in the third chunk claiming a terabyte ends the storage there."""
    if not _writes_mcap():
        pytest.skip("this rosbags writes no MCAP")
    rng = np.random.default_rng(12)
    want = clouds_of(rng, "velodyne", [50_000] * 4)
    write_cloud_bag(tmp_path / "bag", want, storage="mcap")
    f = next((tmp_path / "bag").glob("*.mcap"))
    data = bytearray(f.read_bytes())
    chunks = _chunk_offsets(bytes(data))
    assert len(chunks) == 4
    first_record = chunks[2] + 9 + 40  # chunk header: times, sizes, crc, "" compression
    assert data[first_record] == 0x05  # a Message record
    struct.pack_into("<Q", data, first_record + 1, 1 << 40)
    f.write_bytes(bytes(data))
    got, bag = read(tmp_path / "bag")
    assert bag.counters == {"bag_bad_messages": 0, "truncated_file": 1}
    assert "storage unreadable after message 2" in bag.truncation
    assert str(tmp_path) in bag.truncation
    assert_same(got, want[:2])


def test_unreadable_bag_is_one_line_error(tmp_path):
    write_cloud_bag(tmp_path / "bag", clouds_of(np.random.default_rng(13), "velodyne", [5]))
    db3 = next((tmp_path / "bag").glob("*.db3"))
    db3.write_bytes(b"this is no database" * 50)
    for call in (bag_topics, CloudBag, has_clouds):
        with pytest.raises(lidarnn.Error, match="cannot read ROS 2 bag") as e:
            call(tmp_path / "bag")
        assert "\n" not in str(e.value)
    with pytest.raises(lidarnn.Error, match="no such file"):
        bag_topics(tmp_path / "bag" / "missing.db3")


def test_real_packet_bag_has_no_clouds():
    bag = real_file("robosense-helios16p")
    assert bag_topics(bag) == [("/robosense_packets", "robosense_msgs/msg/RobosenseScan", 5)]
    assert not has_clouds(bag) and not has_clouds(bag / "rosbag2_2023_08_03-11_02_46_0.db3")
    with pytest.raises(lidarnn.Error, match="/robosense_packets"):
        CloudBag(bag)


@pytest.mark.filterwarnings("error:invalid value encountered in cast:RuntimeWarning")
def test_damaged_point_times_cost_those_points_only(tmp_path):
    """fuzz/regressions/pointcloud2 (found by fuzz_pointcloud2.py): simulated VLP-16 clouds
    whose per-point times are partly damaged (velodyne "time" 6e37 s, rslidar "timestamp"
    1e30 s or NaN) made numpy casts of garbage, INT64_MIN stamps, and the relative times
    absolute. The other points keep their times, within the sweep; the damaged ones have none."""
    from lidarnn import sequence
    from lidarnn.pointcloud2 import POINTCLOUD2, _humble

    regressions = Path(__file__).resolve().parents[2] / "fuzz/regressions/pointcloud2"
    msgs = [
        _humble().deserialize_cdr((regressions / name).read_bytes(), POINTCLOUD2)
        for name in ("relative-time-damaged", "absolute-time-damaged")
    ]
    write_bag(
        tmp_path / "bag",
        [("/points", m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m) for m in msgs[:1]],
    )
    frames = [next(iter(lidarnn.open(tmp_path / "bag")))]
    for m in msgs:
        cloud = decode_pointcloud2(m)
        frames.append(sequence.project(cloud, sequence.fit_grid([cloud]), 0, 100_000_000))
    for f in frames:
        start = f.meta["stamp_ns"]
        assert start == 1_700_000_000_000_000_000
        known = f.stamp_ns[f.valid & (f.stamp_ns != 0)]
        assert known.size >= 0.7 * f.num_valid
        assert known.min() >= start and known.max() < start + 100_000_000


def test_signalling_nans_are_nans_without_a_warning():
    """fuzz/regressions/pointcloud2/time-signalling-nan: damaged bytes that make a signalling
    NaN (here a time, 0xffbbc69b) warned "invalid value encountered in cast" in every float
    cast, as a garbage integer cast does; in float64 coordinates as well. They are NaN."""
    import warnings
    from lidarnn import sequence
    from lidarnn.pointcloud2 import POINTCLOUD2, _humble

    ts = _humble()
    rng = np.random.default_rng(11)
    xyz = rng.uniform(-20, 20, (40, 3))
    time = np.linspace(0, 0.09, 40).astype(np.float32)
    msg = cloud_message(T0_NS, xyz.astype(np.float32), {"time": time})  # then float64 x y z
    time.view(np.uint32)[3] = 0xFFBBC69B
    xyz.view(np.uint64)[5, 1] = 0x7FF0000000000001  # a float64 signalling NaN
    Field = ts.types["sensor_msgs/msg/PointField"]
    data = np.zeros(40, [("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("time", "<f4")])
    data["x"], data["y"], data["z"], data["time"] = *xyz.T, time
    msg.fields = [
        Field(name=n, offset=o, datatype=d, count=1)
        for n, o, d in (("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("time", 24, 7))
    ]
    msg.point_step, msg.row_step = 28, 28 * 40
    msg.data = data.view(np.uint8)
    raw = ts.serialize_cdr(msg, POINTCLOUD2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cloud = decode_pointcloud2(ts.deserialize_cdr(raw, POINTCLOUD2))
        stamps = sequence.point_stamps_ns(cloud.fields, T0_NS)
    assert np.isnan(cloud.xyz[5, 1]) and np.isnan(cloud.fields["time"][3])
    assert stamps[3] == 0 and stamps[4] == T0_NS + round(float(time[4]) * 1e9)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    from lidarnn.sim import simulate

    path = tmp_path_factory.mktemp("pc2out") / "d.pcap"
    simulate(path, frames=3, seed=9, speed_mps=8.0)
    return path, [f for f in lidarnn.open(path) if f.complete]


def _same_frames(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.shape == y.shape and np.array_equal(x.valid, y.valid)
        assert np.array_equal(x.xyz[x.valid], y.xyz[y.valid])  # float32 both ways: exact
        assert np.array_equal(x.intensity[x.valid], y.intensity[y.valid])
        assert x.start_ns == y.start_ns


@pytest.mark.skipif(not _writes_mcap(), reason="this rosbags writes no MCAP")
def test_frames_as_a_lone_mcap_file_read_back_by_mcap_and_lidarnn(drive, tmp_path):
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    from lidarnn.pointcloud2 import write_frames

    _, frames = drive
    out = tmp_path / "out.mcap"
    assert write_frames(out, frames, frame_id="rslidar") == len(frames)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]  # one file, no folder
    # the mcap library reads it: one channel of CDR PointCloud2, a message a frame
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with out.open("rb") as fh:
        reader = make_reader(fh)
        (schema,) = reader.get_summary().schemas.values()
        assert schema.name == "sensor_msgs/msg/PointCloud2" and schema.encoding == "ros2msg"
        msgs = list(reader.iter_messages(topics=["/points"]))
    assert len(msgs) == len(frames)
    for (_, channel, m), f in zip(msgs, frames):
        assert channel.message_encoding == "cdr" and m.log_time == f.start_ns
        msg = ts.deserialize_cdr(m.data, schema.name)
        rings, cols = f.shape
        assert (msg.height, msg.width) == (rings, cols)  # organized: a row a ring
        assert msg.header.frame_id == "rslidar"
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == f.start_ns
        names = {p.name: (p.datatype, p.offset) for p in msg.fields}
        assert names == {"x": (7, 0), "y": (7, 4), "z": (7, 8), "intensity": (7, 12),
                         "ring": (4, 16), "time": (7, 18)}  # fmt: skip
        pts = np.frombuffer(msg.data.tobytes(), np.dtype({
            "names": list(names), "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
            "offsets": [v[1] for v in names.values()], "itemsize": msg.point_step,
        })).reshape(rings, cols)  # fmt: skip
        assert np.isnan(pts["x"][~f.valid]).all() and np.isfinite(pts["x"][f.valid]).all()
        assert np.array_equal(pts["ring"], np.repeat(np.arange(rings), cols).reshape(rings, cols))
        t = pts["time"][f.valid]
        assert t.min() >= 0 and t.max() < 0.2  # seconds after the header stamp, one sweep
    # and lidarnn opens the lone file as it opens a bag
    _same_frames(list(lidarnn.open(out)), frames)


def test_frames_as_a_sqlite3_bag(drive, tmp_path):
    from rosbags.rosbag2 import Reader

    from lidarnn.pointcloud2 import write_frames

    _, frames = drive
    write_frames(tmp_path / "bag", frames, storage="sqlite3")
    with Reader(tmp_path / "bag") as r:
        assert [c.msgtype for c in r.connections] == ["sensor_msgs/msg/PointCloud2"]
        assert r.message_count == len(frames)
    _same_frames(list(lidarnn.open(tmp_path / "bag")), frames)


def test_a_lone_mcap_file_without_a_summary_is_a_clear_error(tmp_path):
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    with pytest.raises(lidarnn.Error, match="cut.mcap"):
        list(lidarnn.open(bad))


def test_a_dual_return_capture_writes_its_second_return_beside(tmp_path):
    from lidarnn.pointcloud2 import write_frames
    from lidarnn.sim import simulate

    simulate(tmp_path / "dual.pcap", frames=2, seed=12, dual=True)
    frames = [f for f in lidarnn.open(tmp_path / "dual.pcap") if f.complete]
    assert frames and all(f.second is not None for f in frames)
    write_frames(tmp_path / "bag", frames, storage="sqlite3")
    topics = {t: n for t, _, n in bag_topics(tmp_path / "bag")}
    assert topics == {"/points": len(frames), "/points_second": len(frames)}
    _same_frames(list(lidarnn.open(tmp_path / "bag")), frames)  # /points: the first return
    second = list(lidarnn.open(tmp_path / "bag", topic="/points_second"))
    for a, f in zip(second, frames):
        assert np.array_equal(a.valid, f.second.valid)
        assert np.array_equal(a.xyz[a.valid], f.second.xyz[f.second.valid])
