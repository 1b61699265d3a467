"""Option flags from the option tables (lidarnn.config.TABLES) and the run's config from the
--config file and the flags given over it."""

from __future__ import annotations

import argparse
import sys

from ._common import positive

#: Old flag -> the option it sets: still accepted for one release, with a one-line warning.
RENAMED_FLAGS = {
    "--calibration": "calibration_file",
    "--resolution": "distance_resolution_m",
    "--msop-port": "data_port",
    "--difop-port": "info_port",
    "--min-range": "min_range_m",
    "--max-range": "max_range_m",
    "--user-layer": "user_layer_bytes",
    "--tail-layer": "tail_layer_bytes",
    "--timeout": "timeout_s",
    "--period": "period_s",
    "--voxel": "voxel_m",
    "--max-correspondence": "max_correspondence_m",
}

#: Options without a flag, set in the --config file only: the odometry's range gate would share
#: the reader's flags.
CONFIG_ONLY = {"odometry": {"min_range_m", "max_range_m"}}

#: Options whose flag takes numbers above 0 only (a usage error otherwise).
_POSITIVE = {"max_bases", "max_correspondence_m", "threads", "rings", "columns", "period_s"}

#: Reader options a point-cloud sequence reads too.
_SHARED = {"split_deg", "topic"}

_TITLES = {
    "reader": "decoder options (section reader: of --config)",
    "sequence": "point-cloud sequence options (folders, globs, PointCloud2 bags; section "
    "sequence: of --config)",
    "odometry": "odometry options (section odometry: of --config)",
}


def flag_of(name: str) -> str:
    """The flag of an option: its name with dashes."""
    return "--" + name.replace("_", "-")


def warn_flag(old: str, new: str) -> None:
    print(f"lidarnn: warning: {old} is deprecated, use {new}", file=sys.stderr)


class Renamed(argparse.Action):
    """A deprecated flag: warns (one line on stderr) and stores into the new flag's dest."""

    def __init__(self, option_strings, dest, new: str | None = None, **kw):
        super().__init__(option_strings, dest, **kw)
        self.new = new or flag_of(dest)

    def __call__(self, parser, ns, values, option_string=None):
        warn_flag(option_string, self.new)
        setattr(ns, self.dest, values)


class OptionAction(argparse.Action):
    """Stores an option's value and notes (section, name) in ``given_options``: the flags
    given override the --config file. A flag of RENAMED_FLAGS warns; ``--no-X`` sets X off."""

    def __init__(self, option_strings, dest, section: str, **kw):
        super().__init__(option_strings, dest, **kw)
        self.section = section

    def __call__(self, parser, ns, values, option_string=None):
        if self.nargs == 0:
            values = not option_string.startswith("--no-")
        if option_string in RENAMED_FLAGS:
            warn_flag(option_string, flag_of(self.dest))
        setattr(ns, self.dest, values)
        ns.given_options = {*getattr(ns, "given_options", ()), (self.section, self.dest)}


def _flag_kwargs(o) -> dict:
    from ..nn import ENGINES

    if o.type == "bool":
        return {"nargs": 0}
    kind = {"int": int, "float": float, "str": str, "list": str}[o.type]
    kw = {"type": positive(kind) if o.name in _POSITIVE else kind}
    if o.name == "engine":
        kw["choices"] = list(ENGINES)
    if o.name == "time_source":
        kw["choices"] = ["sensor", "capture"]
    if o.type == "list":
        kw["metavar"] = "FILE"
    return kw


def add_option_flags(p: argparse.ArgumentParser, section: str, only=None) -> None:
    """One flag per option of a section of lidarnn.config.TABLES (``--name-with-dashes``,
    ``--no-name`` for a switch), its help the option's doc, its default the option's; and the
    section's deprecated spellings of RENAMED_FLAGS, hidden. ``only``: these options alone (a
    command that reads one option of another section, as decode reads include_incomplete)."""
    from ..config import TABLES

    g = p.add_argument_group(_TITLES[section]) if only is None else p
    skip = CONFIG_ONLY.get(section, set())
    for o in TABLES[section]:
        if o.name in skip or (only is not None and o.name not in only):
            continue
        flags = [flag_of(o.name)] + (["--no-" + flag_of(o.name)[2:]] if o.type == "bool" else [])
        shown = "" if o.default in (None, "") else f" (default {o.default})"
        if o.name == "metric":
            shown = " (default point_to_plane; point_to_point for clouds without rings)"
        g.add_argument(
            *flags,
            dest=o.name,
            action=OptionAction,
            section=section,
            default=o.default,
            help=o.doc.replace("%", "%%") + shown,
            **_flag_kwargs(o),
        )
        for old, name in RENAMED_FLAGS.items():
            if name == o.name:
                g.add_argument(
                    old,
                    dest=o.name,
                    action=OptionAction,
                    section=section,
                    default=argparse.SUPPRESS,
                    help=argparse.SUPPRESS,
                    **_flag_kwargs(o),
                )


def add_reader_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        metavar="YAML",
        help="options from this file (docs/config.md); flags given override it",
    )
    add_option_flags(p, "reader")
    add_option_flags(p, "sequence")


def run_config(a: argparse.Namespace):
    """The run's config: the --config file (if any), then the flags given over it."""
    import dataclasses

    from .. import config

    cfg = config.load(a.config) if getattr(a, "config", None) else config.RunConfig()
    given = set(getattr(a, "given_options", ()))
    changes = {}
    for section in config.TABLES:
        values = {name: getattr(a, name) for s, name in given if s == section}
        if section == "odometry" and getattr(a, "cache_mib", None) is not None:
            values["cache_bytes"] = int(a.cache_mib * 2**20)
            given.add(("odometry", "cache_bytes"))
        if values:
            changes[section] = config.update(getattr(cfg, section), values, "command line")
    given_names = cfg.given | {f"{s}.{n}" for s, n in given}
    return dataclasses.replace(cfg, **changes, given=frozenset(given_names))


def reader_options(source, cfg) -> dict:
    """The reader options set (not at their default), for the kind of source the input is
    (packets or point clouds); one that applies to the other kind only is an error."""
    from .. import Error, bag
    from ..io import source_kind

    kind = source_kind(source, cfg.reader.topic)
    packet = {k: v for k, v in cfg.reader.changed().items() if k != "sensor"}
    cloud = cfg.sequence.changed()
    if kind == "packets":
        wrong = sorted(cloud)
    else:
        wrong = sorted(k for k in packet if k not in _SHARED)
        if cfg.reader.sensor not in ("auto", "organized"):
            wrong.insert(0, "sensor")
    if wrong:
        what = "packet captures" if kind != "packets" else "point-cloud sequences"
        raise Error(
            f"{', '.join(map(flag_of, wrong))}: only for {what}; {source} is "
            f"{'a point-cloud sequence' if kind != 'packets' else 'a packet capture'}"
        )
    bag_only = [k for k in ("msg_dir", "topic") if k in packet]
    if bag_only and not bag.is_bag(str(source)):
        raise Error(f"{', '.join(map(flag_of, bag_only))}: only for ROS 2 bags, not {source}")
    if kind == "packets":
        return packet
    return {**{k: v for k, v in packet.items() if k in _SHARED}, **cloud}


def check_decoded(source, reader, describe: str, st: dict, unknown: dict | None = None) -> None:
    """A run that decoded no data packet is an error (exit 2), in one line saying what arrived
    and why none of it decoded, instead of an empty result: for a live source what the socket
    saw, for a capture or bag the packets it holds (ports, sizes) and the sensors tried. A
    --sensor override that the packets contradict is a warning on stderr."""
    for key, n in sorted(st.items()):
        if key.startswith("sensor_override_looks_like_") and n:
            other = key.removeprefix("sensor_override_looks_like_")
            print(
                f"lidarnn: warning: --sensor {reader.sensor}, but {n} of the first packets look "
                f"like {other}'s (try --sensor auto or --sensor {other})",
                file=sys.stderr,
            )
    if st.get("data_packets", 0) > 0 or "records" not in st:  # "records": a packet source
        return
    from .. import Error

    live = str(source).startswith("udp://")
    if not st.get("records", 0):
        wait = f" in {reader.timeout_s:g} s" if live and reader.timeout_s else ""
        raise Error(f"{describe}: no {'UDP datagram arrived' if live else 'packet'}{wait}")
    if live:
        why = {
            "udp_rejected_source": f"not from --sensor-address {reader.sensor_address}",
            "foreign": "not a known sensor's packets on the data port",
            "malformed": "malformed",
            "info_packets": "info packets",
            "udp_queue_overflow": "dropped at the full queue",
            "udp_kernel_drops": "dropped by the kernel",
        }
        parts = [f"{st[k]} {text}" for k, text in why.items() if st.get(k)]
        raise Error(f"{describe}, 0 decoded: {', '.join(parts) or 'no sensor recognised in them'}")
    raise Error(f"{describe}: {nothing_decoded(reader, st, unknown or {})}")


def nothing_decoded(reader, st: dict, unknown: dict) -> str:
    """What a capture held that decoded nothing, and what to try: '2,269 UDP datagrams on ports
    2368 (1,902), 8308 (367), 512-1,206 bytes: none decoded as rs16 (--sensor); try --sensor
    auto', and the like."""
    from .. import sensors

    n = unknown.get("packets", 0)
    ports = {int(k): v for k, v in unknown.get("ports", {}).items()}
    if n and any(p > 0 for p in ports):
        on = ", ".join(
            f"{p} ({c:,})" if p > 0 else f"other ports ({c:,})" for p, c in sorted(ports.items())
        )
        seen = f"{n:,} UDP datagrams on port{'s' if len(ports) > 1 else ''} {on}"
    elif n:
        seen = f"{n:,} packets"
    else:
        seen = f"{st.get('records', 0):,} records, {st.get('malformed', 0):,} malformed"
    if n:
        lo, hi = unknown.get("bytes_min", 0), unknown.get("bytes_max", 0)
        seen += f", {lo:,} bytes" if lo == hi else f", {lo:,}-{hi:,} bytes"
    given = {
        k: getattr(reader, k)
        for k in ("data_port", "info_port")
        if getattr(reader, k, 0) not in (None, -1, 0)
    }
    flags = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in given.items())
    if given and not set(given.values()) & set(ports):
        why = f"none on {flags}; try the port the sensor sends to (above)"
    elif reader.sensor not in ("auto", None):
        why = f"none decoded as {reader.sensor} (--sensor); try --sensor auto"
    elif 7502 in ports:  # Ouster's lidar port: its packets are recognised by their metadata
        why = "Ouster packets are read with their metadata: --metadata FILE.json (or the JSON "
        why += "beside the capture, with its name)"
    else:
        why = f"no supported sensor ({', '.join(sensors())}); try --sensor"
        why += f" ({flags} given)" if given else " / --data-port"
    return f"{seen}: {why}"
