"""ROS 2 bags (``.db3``, MCAP) of ``sensor_msgs/msg/PointCloud2``, read with ``rosbags``.

PointCloud2 is built into rosbags' ROS 2 Humble typestore, so nothing is registered. Each message
is decoded with one numpy structured dtype made from its PointFields (offsets, counts,
``is_bigendian``, ``point_step`` as the item size, rows taken every ``row_step`` bytes): ``xyz``
as float32 (N, 3) and every other field in its own type, native byte order.

As for packet bags (:mod:`lidarnn.bag`): a bag that cannot be opened is one ``lidarnn.Error``; a
message that does not deserialize or whose layout does not hold together costs that message only
(counted in ``bag_bad_messages``); storage unreadable part-way ends the clouds there
(``truncated_file``), every earlier one kept. Points are returned as stored: NaN points stay
(filtering them is the consumer's job).

:func:`write_cloud_bag` writes real bags in the layouts real drivers publish (:data:`LAYOUTS`),
for tests and fixtures.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import os
from pathlib import Path
from typing import Iterable, Iterator, Optional

import numpy as np

from ._core import Error
from .bag import (
    _one_line,
    _serde_errors,
    describe as _describe_bag,
    open_reader,
    require_rosbags,
    storage_messages,
)
from .formats import MAX_ARRAY_BYTES
from .sequence import Cloud

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"

# PointField.datatype -> numpy type (sensor_msgs/msg/PointField constants INT8=1 .. FLOAT64=8)
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)

#: Field layouts (name, PointField datatype, offset) of the clouds real drivers publish, and
#: :data:`LAYOUT_POINT_STEPS` their point_step. The ROS 2 drivers that fill PointCloud2 by hand
#: use sensor_msgs' ``addPointField``, which packs fields back to back with no alignment; PCL's
#: ``toROSMsg`` (ouster-ros) keeps the C++ struct's offsets and size.
LAYOUTS: dict[str, list[tuple[str, int, int]]] = {
    # ros-drivers/velodyne (ROS 2), velodyne_pointcloud/src/lib/pointcloudXYZIRT.cpp via
    # datacontainerbase.hpp: time is seconds after the header stamp. 22 bytes, no padding (the
    # ROS 1 driver's PCL PointXYZIR struct was 32).
    "velodyne": [
        ("x", FLOAT32, 0),
        ("y", FLOAT32, 4),
        ("z", FLOAT32, 8),
        ("intensity", FLOAT32, 12),
        ("ring", UINT16, 16),
        ("time", FLOAT32, 18),
    ],
    # ouster-lidar/ouster-ros, include/ouster_ros/os_point.h: ouster_ros::Point (the default
    # "original" point type), EIGEN_ALIGN16 with PCL_ADD_POINT4D, so x y z are padded to 16 and
    # the struct to 48; t is ns after the scan's first column; ring 0 is the top beam.
    "ouster": [
        ("x", FLOAT32, 0),
        ("y", FLOAT32, 4),
        ("z", FLOAT32, 8),
        ("intensity", FLOAT32, 16),
        ("t", UINT32, 20),
        ("reflectivity", UINT16, 24),
        ("ring", UINT16, 26),
        ("ambient", UINT16, 28),
        ("range", UINT32, 32),
    ],
    # RoboSense-LiDAR/rslidar_sdk, src/source/source_pointcloud_ros.hpp toRosMsg, POINT_TYPE_XYZIRT
    # (intensity is uint8 in the driver's point, published as float32); timestamp is absolute s.
    "rslidar": [
        ("x", FLOAT32, 0),
        ("y", FLOAT32, 4),
        ("z", FLOAT32, 8),
        ("intensity", FLOAT32, 12),
        ("ring", UINT16, 16),
        ("timestamp", FLOAT64, 18),
    ],
    # HesaiTechnology/HesaiLidar_ROS_2.0, src/manager/source_driver_ros2.hpp ToRosMsg: the same
    # fields in the same order as rslidar_sdk (ring before timestamp); timestamp absolute s.
    "hesai": [
        ("x", FLOAT32, 0),
        ("y", FLOAT32, 4),
        ("z", FLOAT32, 8),
        ("intensity", FLOAT32, 12),
        ("ring", UINT16, 16),
        ("timestamp", FLOAT64, 18),
    ],
}
LAYOUT_POINT_STEPS = {"velodyne": 22, "ouster": 48, "rslidar": 26, "hesai": 26}


@functools.lru_cache(maxsize=1)
def _humble():
    """rosbags' ROS 2 Humble typestore (PointCloud2 built in), made once: nothing here
    registers types into it."""
    require_rosbags()
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


# ---------------------------------------------------------------------------------------------
# decoding one message


def _field_dtype(msg) -> np.dtype:
    """The structured dtype of one point: the message's fields at their offsets, point_step
    bytes, in its byte order. PCL's "_" padding fields are left out."""
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.name == "_":
            continue
        code = _DATATYPES.get(int(f.datatype))
        if code is None:
            raise Error(f"field {f.name!r} has unknown datatype {int(f.datatype)}")
        count = int(f.count)
        if count < 1:
            raise Error(f"field {f.name!r} has count {count}")
        size = np.dtype(code).itemsize * count
        if int(f.offset) + size > int(msg.point_step):
            raise Error(
                f"field {f.name!r} (offset {int(f.offset)}, {size} bytes) ends past "
                f"point_step {int(msg.point_step)}"
            )
        if f.name in names:
            raise Error(f"field {f.name!r} appears twice")
        names.append(f.name)
        formats.append(order + code if count == 1 else (order + code, (count,)))
        offsets.append(int(f.offset))
    for axis in "xyz":
        if axis not in names:
            raise Error(f"no field {axis!r} (fields: {names})")
        if isinstance(formats[names.index(axis)], tuple):
            raise Error(f"field {axis!r} has count > 1")
    try:
        return np.dtype(
            {
                "names": names,
                "formats": formats,
                "offsets": offsets,
                "itemsize": int(msg.point_step),
            }
        )
    except (ValueError, TypeError) as e:  # a point_step past numpy's item size, a bad name
        raise Error(
            f"fields {names} do not make a point of {int(msg.point_step)} bytes: {_one_line(e)}"
        ) from None


def _check_sizes(msg, dtype: np.dtype, data_bytes: int) -> None:
    height, width, row_step = int(msg.height), int(msg.width), int(msg.row_step)
    if height and width and row_step < width * int(msg.point_step):
        raise Error(
            f"row_step {row_step} is less than width {width} x point_step {int(msg.point_step)}"
        )
    declared = row_step * height
    decoded = height * width * (12 + sum(dtype.fields[n][0].itemsize for n in dtype.names))
    if max(declared, decoded) > MAX_ARRAY_BYTES:
        raise Error(
            f"a cloud of {height} x {width} points ({max(declared, decoded)} bytes) is "
            f"over the limit of {MAX_ARRAY_BYTES} bytes (lidarnn.formats.MAX_ARRAY_BYTES)"
        )
    if data_bytes < declared:
        raise Error(
            f"data holds {data_bytes} bytes, less than row_step {row_step} x height {height}"
        )


def _native_column(values: np.ndarray, n: int) -> np.ndarray:
    """A (height, width[, count]) field view as an (N[, count]) array of its own, native order
    (astype copies: nothing keeps the message buffer alive)."""
    return values.reshape((n,) + values.shape[2:]).astype(values.dtype.newbyteorder("="))


def decode_pointcloud2(msg, name: Optional[str] = None) -> Cloud:
    """A :class:`Cloud` of a deserialized ``sensor_msgs/msg/PointCloud2`` (a rosbags message
    object or anything with its attributes). A layout that does not hold together (a field past
    point_step, an unknown datatype, no x/y/z, data shorter than row_step * height) or a cloud
    over ``MAX_ARRAY_BYTES`` raises ``lidarnn.Error`` saying which."""
    dtype = _field_dtype(msg)
    data = msg.data
    if not isinstance(data, np.ndarray):  # rosbags gives uint8 arrays; bytes or lists by hand
        data = np.frombuffer(bytes(data), np.uint8)
    _check_sizes(msg, dtype, data.nbytes)
    height, width = int(msg.height), int(msg.width)
    stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    n = height * width
    if n:
        points = np.ndarray(
            (height, width), dtype, buffer=data, strides=(int(msg.row_step), int(msg.point_step))
        )
    else:
        points = np.zeros((0, 0), dtype)
    columns = {f: _native_column(points[f], n) for f in dtype.names}
    with np.errstate(invalid="ignore"):  # a signalling NaN (damaged bytes) warns in any cast
        xyz = np.stack([columns.pop(a) for a in "xyz"], axis=1).astype(np.float32, copy=False)
    return Cloud(
        stamp_ns=stamp_ns,
        xyz=xyz,
        fields=columns,
        height=height,
        width=width,
        name=name if name is not None else f"PointCloud2@{stamp_ns}",
    )


# ---------------------------------------------------------------------------------------------
# bags


def bag_topics(source: str | os.PathLike) -> list[tuple[str, str, int]]:
    """(topic, msgtype, message count) of every connection of a ROS 2 bag (a .db3/.mcap file
    with metadata.yaml beside it, or the bag folder), without registering any type."""
    reader = open_reader(source)
    try:
        return [(c.topic, c.msgtype, int(c.msgcount)) for c in reader.connections]
    finally:
        reader.close()


def has_clouds(source: str | os.PathLike, topic: Optional[str] = None) -> bool:
    """Whether the bag has a PointCloud2 topic (the one named, if ``topic`` is given)."""
    return any(
        t == POINTCLOUD2 and (topic is None or name == topic) for name, t, _ in bag_topics(source)
    )


def _cloud_topic(source: str, connections, topic: Optional[str]) -> str:
    counts: dict[str, int] = {}
    types: dict[str, set[str]] = {}
    for c in connections:
        types.setdefault(c.topic, set()).add(c.msgtype)
        if c.msgtype == POINTCLOUD2:
            counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
    listing = sorted((t, m) for t, ms in types.items() for m in ms)
    if topic is not None:
        if topic not in types:
            raise Error(f"{source}: no topic {topic!r}; topics: {listing}")
        if topic not in counts:
            raise Error(
                f"{source}: topic {topic!r} is {', '.join(sorted(types[topic]))}, not {POINTCLOUD2}"
            )
        return topic
    if not counts:
        raise Error(f"{source}: no {POINTCLOUD2} topic; topics: {listing}")
    return min(counts, key=lambda t: (-counts[t], t))


class CloudBag:
    """The clouds of one PointCloud2 topic of a ROS 2 bag. ``topic`` None picks the
    PointCloud2 topic by type; of several, the one with the most messages, ties going to the
    first by name. A bag with no PointCloud2 topic, or a ``topic`` that is missing or of another
    type, is a ``lidarnn.Error`` listing the bag's topics.

    Iterating yields a :class:`Cloud` per message, in bag order, once. A message that does not
    deserialize or decode is counted in ``counters["bag_bad_messages"]`` (the first one's reason
    in ``bad_message``) and skipped; storage unreadable part-way ends the clouds with
    ``counters["truncated_file"] = 1`` and ``truncation`` saying after which message."""

    def __init__(self, source: str | os.PathLike, topic: Optional[str] = None):
        self.source = os.fspath(source)
        self.counters = {"bag_bad_messages": 0, "truncated_file": 0}
        self.truncation = ""
        self.bad_message = ""
        self.msgtype = POINTCLOUD2
        self._done = False  # iterated (or closed) already
        reader = open_reader(source)  # topics listed here, messages read by storage_messages
        try:
            conns = reader.connections
            self.topic = _cloud_topic(self.source, conns, topic)
            self._conns = [c for c in conns if c.topic == self.topic]
            self.messages = sum(int(c.msgcount) for c in self._conns)
        finally:
            reader.close()

    def __iter__(self) -> Iterator[Cloud]:
        if self._done:
            return
        self._done = True
        bad = _serde_errors() + (Error,)
        try:
            for k, (conn, raw) in enumerate(storage_messages(self, self._conns)):
                try:
                    cloud = self._decode(raw, conn.msgtype)
                except bad as e:
                    self.counters["bag_bad_messages"] += 1
                    self.bad_message = self.bad_message or f"message {k + 1}: {_one_line(e)}"
                    continue
                yield cloud
        finally:
            self.close()

    def _decode(self, raw, msgtype: str) -> Cloud:
        # refused before deserializing: the data it holds cannot be smaller
        if len(raw) > MAX_ARRAY_BYTES:
            raise Error(
                f"a message of {len(raw)} bytes is over the limit of {MAX_ARRAY_BYTES} "
                f"bytes (lidarnn.formats.MAX_ARRAY_BYTES)"
            )
        cloud = decode_pointcloud2(_humble().deserialize_cdr(raw, msgtype))
        cloud.name = f"{self.topic}@{cloud.stamp_ns}"
        return cloud

    def close(self) -> None:
        """No more clouds (the storage is open only while iterating)."""
        self._done = True

    def __enter__(self) -> "CloudBag":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def describe(self) -> str:
        return (
            f"{_describe_bag(self.source)} topic {self.topic} ({POINTCLOUD2}, "
            f"{self.messages} messages)"
        )


# ---------------------------------------------------------------------------------------------
# writing (fixtures)


def cloud_message(
    stamp_ns: int,
    xyz,
    fields: Optional[dict] = None,
    layout: str = "velodyne",
    frame_id: str = "lidar",
    height: int = 1,
    bigendian: bool = False,
    point_step: Optional[int] = None,
    row_step: Optional[int] = None,
):
    """A rosbags ``sensor_msgs/msg/PointCloud2`` of N points in a driver's layout
    (:data:`LAYOUTS`), the given fields filled and the layout's others zero. ``height`` > 1
    makes an organized cloud (N = height * width); ``point_step`` / ``row_step`` larger than
    packed add padding after each point / at each row's end."""
    ts = _humble()
    if layout not in LAYOUTS:
        raise Error(f"unknown layout {layout!r}; layouts: {sorted(LAYOUTS)}")
    xyz = np.asarray(xyz)
    fields = dict(fields or {})
    n = len(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise Error(f"xyz must be (N, 3), not {xyz.shape}")
    if height < 1 or n % height:
        raise Error(f"{n} points do not make {height} rows")
    width = n // height
    spec = LAYOUTS[layout]
    packed = LAYOUT_POINT_STEPS[layout]
    point_step = packed if point_step is None else int(point_step)
    row_step = width * point_step if row_step is None else int(row_step)
    if point_step < packed or row_step < width * point_step:
        raise Error(
            f"point_step {point_step} / row_step {row_step} smaller than the layout's "
            f"{packed} / {width * packed}"
        )
    unknown = set(fields) - {name for name, _, _ in spec}
    if unknown:
        raise Error(f"fields {sorted(unknown)} are not in the {layout} layout")
    order = ">" if bigendian else "<"
    dtype = np.dtype(
        {
            "names": [s[0] for s in spec],
            "formats": [order + _DATATYPES[s[1]] for s in spec],
            "offsets": [s[2] for s in spec],
            "itemsize": point_step,
        }
    )
    rows = np.zeros((height, row_step), np.uint8)
    points = rows[:, : width * point_step].view(dtype) if width else np.zeros((height, 0), dtype)
    for axis, name in enumerate("xyz"):
        points[name] = xyz[:, axis].reshape(height, width)
    for name, values in fields.items():
        points[name] = np.asarray(values).reshape(height, width)
    Time, Header = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    PointField, PointCloud2 = ts.types["sensor_msgs/msg/PointField"], ts.types[POINTCLOUD2]
    return PointCloud2(
        header=Header(
            stamp=Time(sec=int(stamp_ns) // 10**9, nanosec=int(stamp_ns) % 10**9), frame_id=frame_id
        ),
        height=height,
        width=width,
        fields=[
            PointField(name=name, offset=offset, datatype=datatype, count=1)
            for name, datatype, offset in spec
        ],
        is_bigendian=bool(bigendian),
        point_step=point_step,
        row_step=row_step,
        data=rows.reshape(-1),
        is_dense=bool(np.isfinite(xyz).all()),
    )


def write_bag(path: str | os.PathLike, messages: Iterable, storage: str = "sqlite3") -> None:
    """Write a ROS 2 bag folder ``path`` (it must not exist) with rosbags' Writer: messages
    are (topic, stamp_ns, msg) of rosbags message objects of the ROS 2 Humble typestore, each
    topic's type taken from its first message; ``storage`` "sqlite3" or "mcap"."""
    ts = _humble()
    from rosbags.rosbag2 import Writer

    kw = _writer_options(storage, Writer)
    try:
        with Writer(Path(path), **kw) as w:
            conns = {}
            for topic, stamp_ns, msg in messages:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=ts)
                w.write(conns[topic], int(stamp_ns), ts.serialize_cdr(msg, msg.__msgtype__))
    except Error:
        raise
    except Exception as e:  # rosbags' WriterError, a path that exists, a message that fails
        raise Error(f"cannot write ROS 2 bag '{os.fspath(path)}': {_one_line(e)}") from None


def _writer_options(storage: str, Writer) -> dict:
    # rosbags >= 0.10.9 asks for the bag version (8: the oldest it writes); older ones write 8
    kw = {"version": 8} if "version" in inspect.signature(Writer).parameters else {}
    if storage == "mcap":
        from rosbags import rosbag2

        if not hasattr(rosbag2, "StoragePlugin"):
            raise Error("this rosbags writes no MCAP bags (rosbags >= 0.11 does)")
        kw["storage_plugin"] = rosbag2.StoragePlugin.MCAP
    elif storage != "sqlite3":
        raise Error(f"unknown bag storage {storage!r} (sqlite3 or mcap)")
    return kw


def write_cloud_bag(
    path: str | os.PathLike,
    clouds: Iterable,
    layout: str = "velodyne",
    storage: str = "sqlite3",
    topic: str = "/points",
    frame_id: str = "lidar",
    height: int = 1,
    bigendian: bool = False,
    point_step: Optional[int] = None,
    row_step: Optional[int] = None,
) -> None:
    """Write a ROS 2 bag of PointCloud2 messages on ``topic``: clouds are (stamp_ns, xyz (N, 3),
    fields dict) in the driver ``layout`` (see :func:`cloud_message` for the others), each
    message stamped stamp_ns in the bag and in its header."""
    write_bag(
        path,
        (
            (
                topic,
                stamp_ns,
                cloud_message(
                    stamp_ns, xyz, f, layout, frame_id, height, bigendian, point_step, row_step
                ),
            )
            for stamp_ns, xyz, f in clouds
        ),
        storage,
    )


def frame_message(frame, frame_id: str = "lidar"):
    """One frame as the organized PointCloud2 the ROS drivers publish (height = rings, width =
    columns; velodyne_pointcloud's fields: x y z and intensity float32, ring uint16, time float32
    seconds after the header stamp), the header stamped at the frame's start_ns; empty cells
    are NaN points (ring still set, intensity and time 0)."""
    rings, columns = frame.valid.shape
    valid = np.asarray(frame.valid, bool)
    xyz = np.where(valid[..., None], frame.xyz, np.nan).astype(np.float32).reshape(-1, 3)
    t = np.where(valid, (frame.stamp_ns - frame.start_ns) * 1e-9, 0.0)
    fields = {
        "intensity": np.where(valid, frame.intensity, 0).astype(np.float32).reshape(-1),
        "ring": np.repeat(np.arange(rings, dtype=np.uint16), columns),
        "time": t.astype(np.float32).reshape(-1),
    }
    return cloud_message(frame.start_ns, xyz, fields, "velodyne", frame_id, height=rings)


def write_frames(
    path: str | os.PathLike,
    frames: Iterable,
    storage: str = "mcap",
    topic: str = "/points",
    frame_id: str = "lidar",
) -> int:
    """Writes frames as PointCloud2 messages (:func:`frame_message`) on ``topic``, one a frame,
    stamped at their start in the bag too (a dual-return frame's other return on ``topic``
    + ``_second``, as ouster-ros publishes its second return): a ROS 2 bag folder (``storage``
    sqlite3 or mcap), or
    for a ``.mcap`` path one MCAP file (the bag's only storage file, which Foxglove, ``ros2 bag``
    and lidarnn all open). The frames are written as they come (one in memory at a time);
    returns how many."""
    path = Path(path)
    count = [0]

    def messages():
        for f in frames:
            count[0] += 1
            yield topic, f.start_ns, frame_message(f, frame_id)
            if f.second is not None:  # a dual-return capture: its other return beside it
                second = dataclasses.replace(f.second, start_ns=f.start_ns)
                yield topic + "_second", f.start_ns, frame_message(second, frame_id)

    if path.suffix.lower() != ".mcap":
        write_bag(path, messages(), storage)
        return count[0]
    if path.exists():
        raise Error(f"cannot write '{path}': it exists")
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.name}.") as tmp:
        folder = Path(tmp) / "bag"
        write_bag(folder, messages(), "mcap")
        (mcap,) = folder.glob("*.mcap")
        shutil.move(mcap, path)
    return count[0]
