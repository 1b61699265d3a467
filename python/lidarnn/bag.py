"""ROS 2 bags (``.db3``, MCAP) of sensor packet messages, read with the ``rosbags`` package.

Bags do not store their message definitions: they are registered at run time from ``.msg``
files — ``msg_dir`` if given, else beside the bag, else the definitions lidarnn ships for
``velodyne_msgs`` and ``robosense_msgs``. Every message type with a ``packets`` list of
``{stamp, data[, size]}`` works; the packets are fed to the same decoders as a pcap.

A bag that cannot be opened (not a database, bad ``metadata.yaml``, missing file) is one
``lidarnn.Error``. A message that does not deserialize costs that message only: it is counted
(``bag_bad_messages``, also in ``malformed``) and the rest are decoded. Storage that becomes
unreadable part-way ends the stream like a cut capture (``truncated_file``), every earlier
message kept.
"""

from __future__ import annotations

import os
import re
import struct
from importlib import metadata
from pathlib import Path
from typing import Iterator, Optional

from ._core import Error

_BUILTIN = Path(__file__).parent / "msgs"

#: The oldest rosbags this reader works with (``Typestore.fielddefs``, 0.10.2); pyproject.toml
#: declares the same floor, and ``make test-min-deps`` runs the bag tests on it.
MIN_ROSBAGS = "0.10.2"

_STORAGE_SUFFIXES = (".db3", ".mcap")


def is_bag(source: str) -> bool:
    p = Path(source)
    return p.suffix in _STORAGE_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").exists())


def _installed_version(package: str) -> Optional[str]:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _release(version: str) -> tuple[int, ...]:
    """The leading numeric release of a version string: "0.10.2rc1" -> (0, 10, 2)."""
    m = re.match(r"\d+(?:\.\d+)*", version)
    return tuple(int(x) for x in m.group(0).split(".")) if m else ()


def require_rosbags() -> None:
    """Raise lidarnn.Error naming the version needed unless a usable rosbags is installed
    (another package may pin an older one beside lidarnn: ouster-sdk 1.0.1 pins 0.9.23)."""
    have = _installed_version("rosbags")
    fix = f"pip install 'rosbags>={MIN_ROSBAGS}'"
    if have is None:
        raise Error(
            f"reading ROS 2 bags needs the package rosbags>={MIN_ROSBAGS}, which is not "
            f"installed: {fix}"
        )
    if _release(have) < _release(MIN_ROSBAGS):
        raise Error(
            f"reading ROS 2 bags needs rosbags>={MIN_ROSBAGS}; rosbags {have} is installed: {fix}"
        )


def _bag_dir(source: Path):
    """The bag folder of a bag folder or of a storage file in one (its metadata.yaml beside),
    and what keeps it (None, or for a lone MCAP file the temporary folder made for it)."""
    if source.is_dir():
        return source, None
    if not source.exists():
        raise Error(f"cannot open ROS 2 bag '{source}': no such file")
    if not (source.parent / "metadata.yaml").exists():
        if source.suffix.lower() == ".mcap":
            return lone_mcap_folder(source)
        raise Error(
            f"cannot open ROS 2 bag '{source}': no metadata.yaml beside it (a bag is "
            f"the folder rosbag2 wrote)"
        )
    return source.parent, None


def lone_mcap_folder(source: Path):
    """A bag folder for a lone MCAP file (as Foxglove and ``lidarnn decode -o x.mcap`` write
    them): a temporary folder holding a link to the file and the metadata.yaml rosbag2 would have
    written, made from the file's own summary (its channels, schemas and message counts, read
    with the ``mcap`` library); (folder, the TemporaryDirectory that removes it)."""
    import tempfile

    from ruamel.yaml import YAML

    summary = _mcap_summary(source)
    stats = summary.statistics
    topics = []
    for cid, ch in sorted(summary.channels.items()):
        schema = summary.schemas.get(ch.schema_id)
        topic = {
            "name": ch.topic,
            "type": schema.name if schema is not None else "",
            "serialization_format": ch.message_encoding,
            "offered_qos_profiles": "",
            "type_description_hash": "",
        }
        n = stats.channel_message_counts.get(cid, 0)
        topics.append({"message_count": n, "topic_metadata": topic})
    start, end = stats.message_start_time, stats.message_end_time
    info = {
        "version": 8,
        "storage_identifier": "mcap",
        "relative_file_paths": [source.name],
        "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": max(0, end - start)},
        "message_count": stats.message_count,
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "files": [],
        "custom_data": None,
        "ros_distro": "",
    }
    tmp = tempfile.TemporaryDirectory(prefix="lidarnn-mcap-")
    folder = Path(tmp.name)
    (folder / source.name).symlink_to(source.resolve())
    with (folder / "metadata.yaml").open("w") as f:
        YAML().dump({"rosbag2_bagfile_information": info}, f)
    return folder, tmp


def _mcap_summary(source: Path):
    """The MCAP file's summary section (mcap library), or a lidarnn.Error saying what is
    wrong: not installed, not an MCAP file, no summary (a recording cut before its end)."""
    try:
        from mcap.reader import make_reader
    except ImportError:
        raise Error(
            f"reading the lone MCAP file '{source}' needs the package mcap: pip install mcap"
        ) from None
    try:
        with source.open("rb") as f:
            summary = make_reader(f).get_summary()
    except Exception as e:  # the mcap library's errors share no base below Exception
        raise Error(f"cannot read MCAP file '{source}': {_one_line(e)}") from None
    if summary is None or summary.statistics is None:
        raise Error(
            f"cannot read MCAP file '{source}': it has no summary section (a recording cut "
            "before its end); `mcap recover` rewrites one"
        )
    return summary


def _find_msg(name: str, dirs: list[Path]) -> Optional[Path]:
    for d in dirs:
        hits = sorted(d.rglob(f"{name}.msg")) if d.is_dir() else []
        if hits:
            return hits[0]
    return None


def _register(typestore, msgtypes: set[str], dirs: list[Path]) -> None:
    from rosbags.typesys import get_types_from_msg

    todo, done, add = list(msgtypes), set(), {}
    while todo:
        t = todo.pop()
        if t in done or t in typestore.fielddefs:
            continue
        done.add(t)
        parts = t.split("/")
        if len(parts) != 3 or not all(parts):
            raise Error(f"bad message type name {t!r} (want package/msg/Name)")
        pkg, _, name = parts
        path = _find_msg(name, dirs)
        if path is None:
            raise Error(
                f"no definition for message type {t} (looked for {name}.msg in "
                f"{', '.join(map(str, dirs))}); pass msg_dir="
            )
        try:
            types = get_types_from_msg(path.read_text(), t)
        except Exception as e:  # rosbags' parser errors have no common base below Exception
            raise Error(f"{path}: not a usable message definition: {e}") from None
        add.update(types)
        # nested types of the same package, named without it in the file
        for _, fields in types.values():
            for _, (kind, spec) in fields:
                todo += [_qualified(sub, pkg) for sub in _nested_names(kind, spec)]
    try:
        typestore.register(add)
    except Exception as e:  # a definition clashing with a built-in one
        raise Error(f"cannot register message types {sorted(add)}: {e}") from None


def _qualified(name: str, pkg: str) -> str:
    """A nested type as the typestore names it: Name -> pkg/msg/Name, p/Name -> p/msg/Name."""
    full = name if "/" in name else f"{pkg}/msg/{name}"
    return full.replace("/", "/msg/") if full.count("/") == 1 else full


def _nested_names(kind, spec) -> list[str]:
    from rosbags.interfaces import Nodetype

    if kind == Nodetype.NAME:
        return [spec]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        inner_kind, inner = spec[0]
        return _nested_names(inner_kind, inner)
    return []


def _check_packet_type(typestore, msgtype: str) -> None:
    """A scan type must hold `packets` of {stamp, data}: anything else is no packet stream."""
    from rosbags.interfaces import Nodetype

    _, fields = typestore.fielddefs[msgtype]
    spec = dict(fields).get("packets")
    if (
        spec is None
        or spec[0] not in (Nodetype.SEQUENCE, Nodetype.ARRAY)
        or spec[1][0][0] != Nodetype.NAME
    ):
        raise Error(f"message type {msgtype} has no 'packets' list of messages")
    packet = _qualified(spec[1][0][1], msgtype.split("/")[0])
    have = {name for name, _ in typestore.fielddefs[packet][1]}
    if not {"stamp", "data"} <= have:
        raise Error(f"message type {packet} (the packets of {msgtype}) has no 'stamp' and 'data'")


def open_reader(source: str | os.PathLike):
    """An opened rosbags Reader of a bag folder or of a storage file in one; a bag that cannot
    be opened (not a database, bad metadata.yaml, missing file) is one lidarnn.Error line."""
    require_rosbags()
    from rosbags.rosbag2 import Reader

    bag, keep = _bag_dir(Path(source))
    try:
        reader = Reader(bag)
        reader.open()
    except Exception as e:  # sqlite, YAML, MCAP and rosbags' own errors: one clear line
        raise Error(f"cannot read ROS 2 bag '{os.fspath(source)}': {_one_line(e)}") from None
    reader.lidarnn_folder = keep  # a lone MCAP file's folder lives as long as its reader
    return reader


def storage_messages(owner, connections) -> Iterator[tuple[object, bytes]]:
    """(connection, raw message) of the bag ``owner.source``'s messages on ``connections``
    (matched by topic and type), in bag order. The bag is opened here, by the thread that reads
    it, and closed when done: rosbags 0.10's sqlite3 objects work in their own thread only, and
    an odometry run reads on a thread of its own. Storage that becomes unreadable part-way ends
    it like a cut capture: it sets ``owner.counters["truncated_file"]`` and ``owner.truncation``."""
    reader = open_reader(owner.source)
    try:
        wanted = {(c.topic, c.msgtype) for c in connections}
        messages = reader.messages(
            connections=[c for c in reader.connections if (c.topic, c.msgtype) in wanted]
        )
        read = 0
        while True:
            try:
                conn, _, raw = next(messages)
            except StopIteration:
                return
            # a damaged database page or MCAP chunk: the storage readers (sqlite3 or apsw, mcap
            # with lz4 / zstd, by rosbags version) share no exception base
            except Exception as e:  # noqa: BLE001
                owner.counters["truncated_file"] = 1
                owner.truncation = (
                    f"{owner.source}: storage unreadable after message {read}: {_one_line(e)}"
                )
                return
            read += 1
            yield conn, raw
    finally:
        reader.close()


# What a message that does not deserialize raises: rosbags >= 0.11 wraps struct / unicode /
# value errors in SerdeError, 0.10 lets them through; short buffers also surface as IndexError.
def _serde_errors() -> tuple[type[BaseException], ...]:
    from rosbags.serde import SerdeError

    return (SerdeError, struct.error, ValueError, IndexError, TypeError, OverflowError)


class Bag:
    """An opened bag: its packet topics found and their types registered. Iterating yields
    (payload, capture_ns, dst_port=0) of every packet, in bag order, once."""

    def __init__(
        self, source: str | os.PathLike, msg_dir: Optional[str] = None, topic: Optional[str] = None
    ):
        self.source = os.fspath(source)
        self.counters = {"bag_bad_messages": 0, "truncated_file": 0}
        self.truncation = ""
        self._done = False  # iterated (or closed) already
        from rosbags.typesys import Stores, get_typestore

        self._typestore = get_typestore(Stores.ROS2_HUMBLE)
        beside = Path(source) if Path(source).is_dir() else Path(source).parent  # the .msg files
        dirs = ([Path(msg_dir)] if msg_dir else []) + [beside, _BUILTIN]
        reader = open_reader(source)  # topics listed here, messages read by storage_messages
        try:
            self._conns = self._packet_connections(reader.connections, topic)
            _register(self._typestore, {c.msgtype for c in self._conns}, dirs)
            for t in {c.msgtype for c in self._conns}:
                _check_packet_type(self._typestore, t)
        finally:
            reader.close()

    def _packet_connections(self, all_conns, topic: Optional[str]) -> list:
        conns = [
            c
            for c in all_conns
            if (topic is None or c.topic == topic) and c.msgtype.split("/")[-1].endswith("Scan")
        ]
        if topic is not None and not conns:
            raise Error(
                f"{self.source}: no topic {topic!r}; topics: {sorted(c.topic for c in all_conns)}"
            )
        if not conns:
            raise Error(
                f"{self.source}: no packet-scan or sensor_msgs/msg/PointCloud2 topic; "
                f"topics: {sorted((c.topic, c.msgtype) for c in all_conns)}"
            )
        return conns

    def __iter__(self) -> Iterator[tuple[bytes, int, int]]:
        if self._done:
            return
        self._done = True
        serde_errors = _serde_errors()
        try:
            for conn, raw in storage_messages(self, self._conns):
                try:
                    msg = self._typestore.deserialize_cdr(raw, conn.msgtype)
                    pk = [_packet(p) for p in msg.packets]
                except serde_errors:
                    self.counters["bag_bad_messages"] += 1
                    continue
                yield from pk
        finally:
            self.close()

    def close(self) -> None:
        """No more messages (the storage is open only while iterating)."""
        self._done = True

    def describe(self) -> str:
        return describe(self.source)


def _packet(p) -> tuple[bytes, int, int]:
    data = p.data[: int(p.size)] if hasattr(p, "size") else p.data
    return bytes(data), int(p.stamp.sec) * 1_000_000_000 + int(p.stamp.nanosec), 0


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= 300 else text[:297] + "..."


def describe(source: str) -> str:
    return f"ROS 2 bag '{os.fspath(source)}'"
