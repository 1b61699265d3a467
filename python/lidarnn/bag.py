"""ROS 2 bags (``.db3``) of sensor packet messages, read with the ``rosbags`` package.

Bags do not store their message definitions: they are registered at run time from ``.msg``
files — ``msg_dir`` if given, else beside the bag, else the definitions lidarnn ships for
``velodyne_msgs`` and ``robosense_msgs``. Every message type with a ``packets`` list of
``{stamp, data[, size]}`` works; the packets are fed to the same decoders as a pcap.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator, Optional

_BUILTIN = Path(__file__).parent / "msgs"


def is_bag(source: str) -> bool:
    p = Path(source)
    return p.suffix == ".db3" or (p.is_dir() and (p / "metadata.yaml").exists())


def _bag_dir(source: str) -> Path:
    p = Path(source)
    return p if p.is_dir() else p.parent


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
        pkg, _, name = t.split("/")
        path = _find_msg(name, dirs)
        if path is None:
            raise ValueError(f"no definition for message type {t} (looked for {name}.msg in "
                             f"{', '.join(map(str, dirs))}); pass msg_dir=")
        types = get_types_from_msg(path.read_text(), t)
        add.update(types)
        # nested types of the same package, named without it in the file
        for _, fields in types.values():
            for _, (kind, spec) in fields:
                for sub in _nested_names(kind, spec):
                    full = sub if "/" in sub else f"{pkg}/msg/{sub}"
                    if full.count("/") == 1:
                        full = full.replace("/", "/msg/")
                    todo.append(full)
    typestore.register(add)


def _nested_names(kind, spec) -> list[str]:
    from rosbags.typesys.base import Nodetype
    if kind == Nodetype.NAME:
        return [spec]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        inner_kind, inner = spec[0]
        return _nested_names(inner_kind, inner)
    return []


def packets(source: str, msg_dir: Optional[str] = None, topic: Optional[str] = None
            ) -> Iterator[tuple[bytes, int, int]]:
    """(payload, capture_ns, dst_port=0) of every packet in the bag, in bag order."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    bag = _bag_dir(source)
    dirs = ([Path(msg_dir)] if msg_dir else []) + [bag, _BUILTIN]
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections
                 if (topic is None or c.topic == topic) and c.msgtype.split("/")[-1].endswith("Scan")]
        if topic is not None and not conns:
            raise ValueError(f"{bag}: no topic {topic!r}; topics: "
                             f"{sorted(c.topic for c in reader.connections)}")
        if not conns:
            raise ValueError(f"{bag}: no packet-scan topic; topics: "
                             f"{sorted((c.topic, c.msgtype) for c in reader.connections)}")
        _register(typestore, {c.msgtype for c in conns}, dirs)
        for conn, _, raw in reader.messages(connections=conns):
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            for p in msg.packets:
                data = p.data[: int(p.size)] if hasattr(p, "size") else p.data
                yield bytes(data), int(p.stamp.sec) * 1_000_000_000 + int(p.stamp.nanosec), 0


def describe(source: str) -> str:
    return f"ROS 2 bag '{os.fspath(source)}'"
