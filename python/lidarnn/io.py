"""Reading sensor data: ``lidarnn.open`` turns a capture into organized frames."""

from __future__ import annotations

import os
from typing import Iterator, Optional

import numpy as np

from . import _core
from ._compat import renamed_kwargs
from .frame import Frame

#: Options only the Python layer reads (ROS 2 bags): (name, type, default, doc), as the rows
#: of ``_core.options("reader")``.
BAG_OPTIONS = [
    (
        "msg_dir",
        "str",
        None,
        "ROS 2 bags: folder with the .msg definitions (default: beside the bag)",
    ),
    ("topic", "str", None, "ROS 2 bags: the packet topic (default: every *Scan topic)"),
]

#: Options ``open`` accepts (all optional) with their docs: the C++ reader's option list
#: (``_core.options("reader")``, the sensor being ``open``'s own argument) and the bag options.
OPTIONS = {
    name: doc for name, _, _, doc in [*_core.options("reader"), *BAG_OPTIONS] if name != "sensor"
}

#: Deprecated option names (old -> new): still accepted, with a DeprecationWarning.
RENAMED = {"msop_port": "data_port", "difop_port": "info_port"}


def _renamed_options(options: dict, where: str) -> dict:
    """``options`` with the deprecated names of RENAMED moved to their new ones (one warning
    each)."""
    old = {k: v for k, v in options.items() if k in RENAMED}
    if not old:
        return options
    rest = {k: v for k, v in options.items() if k not in RENAMED}
    return {**rest, **renamed_kwargs(old, RENAMED, where, frozenset(rest))}


def _grid_frame(g: dict, d: dict, second: Optional[Frame]) -> Frame:
    cal = d["calibration"]
    ch = np.asarray(d["channel_of_ring"], dtype=np.uint8)
    meta = d["meta"]
    return Frame(
        xyz=g["xyz"],
        valid=g["valid"].view(bool),
        intensity=g["intensity"],
        stamp_ns=g["stamp_ns"],
        sensor=d["sensor"],
        index=d["index"],
        second=second,
        raw_distance=g["raw_distance"],
        azimuth_cdeg=g["azimuth_cdeg"],
        range_mm=g["range_mm"],
        signal=g["signal"],
        near_ir=g["near_ir"],
        channel_of_ring=ch,
        vertical_deg=np.asarray(cal["vertical_deg"])[ch],
        horizontal_deg=np.asarray(cal["horizontal_deg"])[ch],
        calibration=cal,
        stamp_source=d["stamp_source"],
        split_deg=d["split_deg"],
        column_step_deg=d["column_step_deg"],
        meta=dict(meta),
        start_ns=int(meta["stamp_ns"]),
        end_ns=int(meta["end_stamp_ns"]),
        complete=bool(meta["complete"]),
    )


def _to_frame(d: dict) -> Frame:
    second = _grid_frame(d["second"], d, None) if d["second"] is not None else None
    return _grid_frame(d["first"], d, second)


class Stream:
    """An iterable of ``Frame``s over one source, with the reader's counters in ``stats()``."""

    def __init__(self, source: str | os.PathLike, sensor: str = "auto", **options):
        options = _renamed_options(options, "lidarnn.open")
        unknown = set(options) - set(OPTIONS)
        if unknown:
            raise TypeError(f"unknown option(s) {sorted(unknown)}; known: {sorted(OPTIONS)}")
        self.source = os.fspath(source)
        for key in ("calibration_file", "metadata"):
            if isinstance(options.get(key), os.PathLike):
                options[key] = os.fspath(options[key])
        from . import bag

        self._bag = None
        if bag.is_bag(self.source):
            self._bag = bag.Bag(
                self.source, options.pop("msg_dir", None), options.pop("topic", None)
            )
            self._reader = _core.Reader.fed(
                iter(self._bag), {"sensor": sensor, **options}, self._bag.describe()
            )
        else:
            for k in ("msg_dir", "topic"):
                if k in options:
                    raise TypeError(f"option {k!r} applies to ROS 2 bags only")
            self._reader = _core.Reader(self.source, {"sensor": sensor, **options})

    def __iter__(self) -> Iterator[Frame]:
        while (d := self._reader.next()) is not None:
            yield _to_frame(d)

    @property
    def sensor(self) -> str:
        return self._reader.sensor

    def stats(self) -> dict:
        """Counters so far: packets by kind, warnings, frames, points (see docs/frame_contract.md)."""
        st = dict(self._reader.stats())
        if self._bag is not None:  # what the bag reader counted before the packets
            st["bag_bad_messages"] = self._bag.counters["bag_bad_messages"]
            st["malformed"] = st.get("malformed", 0) + self._bag.counters["bag_bad_messages"]
            st["truncated_file"] = max(
                st.get("truncated_file", 0), self._bag.counters["truncated_file"]
            )
        return st

    def info(self) -> dict:
        """What the decoder learned: rpm, return mode, channels, column step, calibration."""
        d = dict(self._reader.info())
        if self._bag is not None and self._bag.truncation:
            d["truncation"] = self._bag.truncation
        return d

    def describe(self) -> str:
        return self._reader.describe()

    def progress(self) -> Optional[float]:
        """The share of the source read (0-1): of a capture or payload file by its bytes; None
        where it is not known (live sources, bags)."""
        if self._bag is not None:
            return None
        done = self._reader.bytes_read()
        try:
            size = os.path.getsize(self.source)
        except OSError:
            return None
        return min(1.0, done / size) if done >= 0 and size > 0 else None

    def unknown_traffic(self) -> dict:
        """The packets not decoded (no sensor recognised, another port, rejected by the
        decoder): ``packets``, ``bytes_min``, ``bytes_max`` and ``ports`` {port: packets} (the
        first 8 ports; -1: the others; 0: a source without ports)."""
        return dict(self._reader.unknown_traffic())


def open(source: str | os.PathLike, sensor: str = "auto", **options):  # noqa: A001
    """Open a capture or a point-cloud sequence and iterate over its organized frames.

    ``source`` is a pcap or pcapng file, a ROS 2 bag (``.db3``/``.mcap`` or its folder) of
    packets or of ``sensor_msgs/msg/PointCloud2``, a raw payload file, ``udp://HOST:PORT``
    (live: binds PORT and the sensor's info port on HOST), or a point-cloud sequence: a folder
    or glob of KITTI ``.bin`` / PCD / PLY / ``.npy`` scans, or one scan. ``sensor`` is "auto"
    (detected from the packets) or a model name from ``lidarnn.sensors()``. Options: packets
    ``lidarnn.io.OPTIONS``, sequences ``lidarnn.sequence.OPTIONS``; a sequence returns a
    :class:`lidarnn.sequence.CloudStream` (the same interface as :class:`Stream`).
    Raises ``lidarnn.Error`` (a ValueError) with what and where on unreadable input.
    """
    options = _renamed_options(options, "lidarnn.open")
    kind = source_kind(source, options.get("topic"))
    if kind == "packets":
        return Stream(source, sensor, **options)
    from .sequence import OPTIONS as CLOUD_OPTIONS, CloudStream

    if sensor not in ("auto", "organized"):
        raise TypeError(
            f"sensor={sensor!r} applies to packet captures; {os.fspath(source)} holds point clouds"
        )
    wrong = set(options) - set(CLOUD_OPTIONS)
    if wrong:
        raise TypeError(
            f"option(s) {sorted(wrong)} apply to packet captures, not to point-cloud "
            f"sequences; these take {sorted(CLOUD_OPTIONS)}"
        )
    return CloudStream(source, bag=kind == "cloud_bag", **options)


def source_kind(source, topic: Optional[str] = None) -> str:
    """ "packets" (pcap, packet bag, raw payloads, UDP), "cloud_bag" (a ROS 2 bag of
    PointCloud2: the topic named, else when it has no packet topic) or "clouds" (scan files)."""
    from . import bag
    from .sequence import is_sequence

    text = os.fspath(source)
    if bag.is_bag(text):
        from .pointcloud2 import POINTCLOUD2, bag_topics

        topics = bag_topics(text)  # the bag opened once to list them
        clouds = {name for name, msgtype, _ in topics if msgtype == POINTCLOUD2}
        if topic is not None:
            return "cloud_bag" if topic in clouds else "packets"
        scans = [t for t, msgtype, _ in topics if msgtype.split("/")[-1].endswith("Scan")]
        return "cloud_bag" if not scans and clouds else "packets"
    return "clouds" if is_sequence(text) else "packets"


def sensors() -> dict[str, str]:
    """Sensor models the decoders know, with a one-line description."""
    return dict(_core.sensors())


def info(source: str | os.PathLike, sensor: str = "auto", **options) -> dict:
    """Read a whole source and summarise it (what ``lidarnn info --json`` prints)."""
    stream = open(source, sensor, **options)
    if not isinstance(stream, Stream):
        return _sequence_info(stream)
    frames = complete = 0
    points_per_frame = []
    stamp_source = columns = None
    for f in stream:
        frames += 1
        columns = f.columns
        complete += bool(f.complete)
        points_per_frame.append(f.num_valid)
        stamp_source = f.stamp_source
    st = stream.stats()
    inf = stream.info()
    return {
        "source": stream.source,
        "describe": stream.describe(),
        "sensor": stream.sensor or None,
        "packets": st.get("packets", 0),
        "data_packets": st.get("data_packets", 0),
        "info_packets": st.get("info_packets", 0),
        "frames": frames,
        "complete_frames": complete,
        "points": int(sum(points_per_frame)),
        "points_per_frame_median": float(np.median(points_per_frame)) if frames else 0.0,
        "rpm": inf.get("rpm"),
        "return_mode": inf.get("return_mode"),
        "columns": columns
        or (int(round(360.0 / inf["column_step_deg"])) if inf.get("column_step_deg") else None),
        "calibration": (inf.get("calibration") or {}).get("source"),
        "stamp_source": stamp_source,
        "malformed": st.get("malformed", 0),
        "foreign": st.get("foreign", 0),
        "dropped": st.get("dropped", 0),
        "truncation": inf.get("truncation") or None,
        "warnings": {k: v for k, v in st.items() if k not in _PLAIN_COUNTERS and v},
        "counters": st,
        "unknown_traffic": stream.unknown_traffic(),
    }


def _sequence_info(stream) -> dict:
    """info() of a point-cloud sequence: the grid, points placed and dropped, stamps."""
    from .sequence import dropped_fraction

    points = [f.num_valid for f in stream]
    st = stream.stats()
    inf = stream.info()
    return {
        "source": stream.source,
        "describe": stream.describe(),
        "sensor": "organized",
        "frames": st["frames"],
        "complete_frames": st["frames"],
        "points": st["points"],
        "points_per_frame_median": float(np.median(points)) if points else 0.0,
        "points_dropped": st["points_dropped"],
        "points_invalid": st["points_invalid"],
        "dropped_fraction": dropped_fraction(st),
        "rings": inf.get("rings"),
        "columns": inf.get("columns"),
        "ring_source": inf.get("ring_source"),
        "vertical_deg": inf.get("vertical_deg"),
        "stamp_source": inf.get("stamp_source"),
        "period_s": inf.get("period_s"),
        "malformed": st["malformed"],
        "notes": inf.get("notes", []),
        "problems": list(stream.problems)[:20],
        "truncation": inf.get("truncation") or None,
        "warnings": {
            k: st[k]
            for k in ("bad_clouds", "bag_bad_messages", "frames_over_dropped", "truncated_file")
            if st.get(k)
        },
        "counters": st,
    }


_PLAIN_COUNTERS = {
    "packets",
    "data_packets",
    "info_packets",
    "records",
    "frames",
    "points",
    "foreign",
    "malformed",
    "non_udp",
    "dropped",
    "complete_frames",
    "gap_firings",
    "column_collisions",
    "ip_fragments",
    "truncated_records",
}
