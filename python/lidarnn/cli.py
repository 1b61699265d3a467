"""The ``lidarnn`` command line: one entry point, one subcommand per task."""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

import numpy as np
from typing import Sequence

EXIT_OK, EXIT_BUG, EXIT_ERROR, EXIT_USAGE = 0, 1, 2, 64
#: Share of flagged frames above which an odometry run fails (exit 2).
MAX_FLAGGED_FRACTION = 0.1
_INPUT_HELP = (
    "pcap/pcapng file, ROS 2 bag (.db3/.mcap or its folder) of packets or "
    "PointCloud2, raw payload file, udp://HOST:PORT (live), or a point-cloud "
    "sequence: a folder or glob of KITTI .bin / PCD / PLY / .npy scans"
)


def _positive(kind):
    """An argparse type: a finite number of `kind` above 0 (a usage error otherwise)."""

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not (0 < v < float("inf")):
            raise argparse.ArgumentTypeError(f"must be finite and > 0, got {text}")
        return v

    parse.__name__ = kind.__name__
    return parse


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


class _Renamed(argparse.Action):
    """A deprecated flag: warns (one line on stderr) and stores into the new flag's dest."""

    def __init__(self, option_strings, dest, new: str | None = None, **kw):
        super().__init__(option_strings, dest, **kw)
        self.new = new or flag_of(dest)

    def __call__(self, parser, ns, values, option_string=None):
        warn_flag(option_string, self.new)
        setattr(ns, self.dest, values)


class _OptionAction(argparse.Action):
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
    from .nn import ENGINES

    if o.type == "bool":
        return {"nargs": 0}
    kind = {"int": int, "float": float, "str": str, "list": str}[o.type]
    kw = {"type": _positive(kind) if o.name in _POSITIVE else kind}
    if o.name == "engine":
        kw["choices"] = list(ENGINES)
    if o.name == "time_source":
        kw["choices"] = ["sensor", "capture"]
    if o.type == "list":
        kw["metavar"] = "FILE"
    return kw


def add_option_flags(p: argparse.ArgumentParser, section: str) -> None:
    """One flag per option of a section of lidarnn.config.TABLES (``--name-with-dashes``,
    ``--no-name`` for a switch), its help the option's doc, its default the option's; and the
    section's deprecated spellings of RENAMED_FLAGS, hidden."""
    from .config import TABLES

    g = p.add_argument_group(_TITLES[section])
    skip = CONFIG_ONLY.get(section, set())
    for o in TABLES[section]:
        if o.name in skip:
            continue
        flags = [flag_of(o.name)] + (["--no-" + flag_of(o.name)[2:]] if o.type == "bool" else [])
        shown = "" if o.default in (None, "") else f" (default {o.default})"
        if o.name == "metric":
            shown = " (default point_to_plane; point_to_point for clouds without rings)"
        g.add_argument(
            *flags,
            dest=o.name,
            action=_OptionAction,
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
                    action=_OptionAction,
                    section=section,
                    default=argparse.SUPPRESS,
                    help=argparse.SUPPRESS,
                    **_flag_kwargs(o),
                )


def _add_reader_options(p: argparse.ArgumentParser) -> None:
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

    from . import config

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


def _reader_options(source, cfg) -> dict:
    """The reader options set (not at their default), for the kind of source the input is
    (packets or point clouds); one that applies to the other kind only is an error."""
    from . import Error, bag
    from .io import source_kind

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


def _check_live(source, reader, describe: str, st: dict) -> None:
    """A live run that decoded no data packet is an error (exit 2), in one line saying what
    arrived and why none of it decoded, instead of an empty result."""
    if not str(source).startswith("udp://") or st.get("data_packets", 0) > 0:
        return
    from . import Error

    if not st.get("records", 0):
        wait = f" in {reader.timeout_s:g} s" if reader.timeout_s else ""
        raise Error(f"{describe}: no UDP datagram arrived{wait}")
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


def _progress():
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}"),
        TimeElapsedColumn(),
        transient=True,
        disable=not sys.stderr.isatty(),
    )


def cmd_info(a: argparse.Namespace) -> int:
    from .io import info

    cfg = run_config(a)
    r = info(a.input, sensor=cfg.reader.sensor, **_reader_options(a.input, cfg))
    _check_live(a.input, cfg.reader, r["describe"], r["counters"])
    if a.json:
        r.pop("counters")
        print(json.dumps(r, indent=2, sort_keys=True))
        return EXIT_OK
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"{a.input}", show_header=False)
    if r["sensor"] == "organized":  # a point-cloud sequence
        return _print_sequence_info(r, t)
    for k in [
        "sensor",
        "describe",
        "packets",
        "data_packets",
        "info_packets",
        "frames",
        "complete_frames",
        "points",
        "points_per_frame_median",
        "rpm",
        "return_mode",
        "columns",
        "calibration",
        "stamp_source",
        "dropped",
        "malformed",
        "foreign",
    ]:
        t.add_row(k, str(r[k]))
    for k, v in sorted(r["warnings"].items()):
        t.add_row(f"warning: {k}", str(v))
    Console().print(t)
    return EXIT_OK


def _print_sequence_info(r: dict, t) -> int:
    from rich.console import Console

    for k in [
        "describe",
        "frames",
        "rings",
        "columns",
        "ring_source",
        "points",
        "points_per_frame_median",
        "points_dropped",
        "points_invalid",
        "stamp_source",
        "period_s",
        "malformed",
    ]:
        t.add_row(k, str(r[k]))
    for k, v in sorted(r["warnings"].items()):
        t.add_row(f"warning: {k}", str(v))
    Console().print(t)
    err = Console(stderr=True)
    for note in r["notes"]:
        err.print(f"note: {note}")
    for problem in r["problems"]:
        err.print(f"skipped: {problem}")
    from .sequence import DROPPED_WARNING_FRACTION

    if r["dropped_fraction"] > DROPPED_WARNING_FRACTION:
        err.print(
            f"warning: {r['points_dropped']} points ({r['dropped_fraction']:.1%}) found no "
            f"cell of the {r['rings']} x {r['columns']} grid; --columns or --rings may fit "
            f"the sensor better"
        )
    if not r["frames"]:
        err.print(f"lidarnn info: error: no cloud could be read from {r['source']}")
        return EXIT_ERROR
    return EXIT_OK


def cmd_decode(a: argparse.Namespace) -> int:
    from . import formats
    from .io import open as open_source

    cfg = run_config(a)
    stream = open_source(a.input, sensor=cfg.reader.sensor, **_reader_options(a.input, cfg))
    out = Path(a.output)
    n = 0
    with _progress() as prog:
        task = prog.add_task("decoding frames", total=None)
        if a.archive:
            frames = list(stream)
            _check_live(a.input, cfg.reader, stream.describe(), stream.stats())
            formats.write_archive(out, frames)
            n = len(frames)
        else:
            out.mkdir(parents=True, exist_ok=True)
            for f in stream:
                formats.write_frame(out / f"frame_{f.index:06d}.{a.format}", f, a.format)
                n += 1
                prog.update(task, advance=1)
    st = stream.stats()
    _check_live(a.input, cfg.reader, stream.describe(), st)
    print(f"{n} frames, {st.get('points', 0)} points -> {out}", file=sys.stderr)
    return EXIT_OK


def cmd_simulate(a: argparse.Namespace) -> int:
    from . import Error
    from .sim import simulate, simulate_sequence

    sequence_only = {
        "--beams": a.beams,
        "--columns": a.columns,
        "--order": a.order,
        "--no-ring-field": a.no_ring_field or None,
        "--no-time-field": a.no_time_field or None,
    }
    if a.format == "pcap":
        given = [k for k, v in sequence_only.items() if v is not None]
        if given:
            raise Error(
                f"{', '.join(given)}: only for --format kitti or pcd (the pcap is an RS-16)"
            )
        r = simulate(
            a.output,
            frames=a.frames,
            rpm=a.rpm,
            dual=a.dual,
            scene=a.scene,
            speed_mps=a.speed_mps,
            yaw_rate_dps=a.yaw_rate_dps,
            seed=a.seed,
            noise_m=a.noise_m,
            tum_path=a.tum,
        )
        print(
            f"{r['packets']} packets, {r['frames']} frames -> {a.output}"
            + (f"; ground truth -> {a.tum}" if a.tum else ""),
            file=sys.stderr,
        )
        return EXIT_OK
    if a.dual:
        raise Error("--dual: only for --format pcap (the sequences hold the strongest return)")
    if a.format == "kitti" and (a.no_ring_field or a.no_time_field):
        raise Error(
            "--no-ring-field, --no-time-field: only for --format pcd (KITTI .bin holds "
            "x y z reflectance)"
        )
    r = simulate_sequence(
        a.output,
        format=a.format,
        beams=_beams(a.beams or "hdl64"),
        frames=a.frames,
        columns=a.columns,
        rpm=a.rpm,
        scene=a.scene,
        speed_mps=a.speed_mps,
        yaw_rate_dps=a.yaw_rate_dps,
        seed=a.seed,
        noise_m=a.noise_m,
        ring_field=not a.no_ring_field,
        time_field=not a.no_time_field,
        order=a.order,
        tum_path=a.tum,
    )
    print(
        f"{r['frames']} scans, {r['points']} points ({r['beams']}: {r['lasers']} lasers x "
        f"{r['columns']} columns, {r['order']} order) -> {a.output}/; poses -> {r['tum']}"
        + (f", {r['poses']}" if r["poses"] else "")
        + (f", {a.tum}" if a.tum else ""),
        file=sys.stderr,
    )
    return EXIT_OK


def _beams(text: str):
    """--beams: a preset name, or N: N beams evenly over -15..+15 deg (sim.uniform_beams)."""
    from . import Error
    from .sim import PRESETS, uniform_beams

    if text in PRESETS:
        return text
    if not text.isdigit():
        raise Error(
            f"--beams must be one of {', '.join(PRESETS)} or a number of beams, got {text!r}"
        )
    return uniform_beams(int(text))


def cmd_bench(a: argparse.Namespace) -> int:
    from . import bench

    if a.what == "nn":
        return _bench_nn(a)
    rows = bench.run(a.what, input=a.input, seconds=a.seconds)
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        bench.print_table(rows)
    return EXIT_OK


def _bench_nn(a: argparse.Namespace) -> int:
    from . import bench, bench_nn

    workloads = []
    for cols in (
        [900, 1800] if a.frame_points == "both" else [900 if a.frame_points == "14400" else 1800]
    ):
        if a.source in ("sim", "all"):
            workloads.append(bench_nn.workload_sim(cols))
    if a.source in ("real", "all"):
        workloads += bench_nn.real_workloads()
    rows, tables = [], []
    threads = tuple(sorted({1, a.threads}))
    for w in workloads:
        r, stats = bench_nn.run_workload(
            w, reps=a.reps, threads=threads, peers=not a.no_peers, max_distance=a.max_distance_m
        )
        rows += r
        rows += bench_nn.icp_measured(w, reps=a.reps, peers=not a.no_peers)
        if a.plot:
            path = Path(a.plot)
            out = path.with_name(f"{path.stem}_{len(tables)}{path.suffix}")
            bench_nn.plot_histogram(stats, str(out), w["name"])
        tables.append(w["name"])
    peak = bench_nn.brute_peak()
    m = {**bench.machine(), "brute_peak_pairs_per_s": peak["pairs_per_s_median"]}
    for r in rows:
        r["machine"] = m
    icp = bench_nn.icp_iterations(rows)  # derived from the rows: build + i * query
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        bench_nn.print_table(rows, icp)
        print(
            f"brute-force ceiling (its inner loop in L1, 1 thread): "
            f"{peak['pairs_per_s_median']:.3g} pairs/s"
        )
    return EXIT_OK


def cmd_odometry(a: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from . import evaluation, pipeline
    from .io import open as open_source

    cfg = run_config(a)
    if a.dump_config:
        from .config import dump

        print(dump(cfg), end="")
        return EXIT_OK
    if a.input is None or a.output is None:
        from . import Error

        raise Error("an input and -o/--output are needed (only --dump-config runs without them)")
    config = cfg.odometry.changed()
    if "odometry.metric" in cfg.given:  # else the run's choice (point to point without rings)
        config["metric"] = cfg.odometry.metric
    gt = evaluation.load_ground_truth(a.ground_truth, a.calib)
    prior = pipeline.Prior(*evaluation.read_tum(a.prior)) if a.prior else None
    err = Console(stderr=True)
    live = str(a.input).startswith("udp://")  # opened here to say at the end what arrived
    options = _reader_options(a.input, cfg)
    source = open_source(a.input, cfg.reader.sensor, **options)
    with _progress() as prog:
        task = prog.add_task("registering frames", total=None)
        try:
            r = pipeline.run(
                source,
                config,
                sensor=cfg.reader.sensor,
                reader_options=options,
                complete_only=not cfg.odometry.include_incomplete,
                max_frames=a.max_frames,
                on_frame=lambda _: prog.update(task, advance=1),
                prior=prior,
            )
        except KeyboardInterrupt:  # live mode: Ctrl-C ends the run, nothing is written
            return 130
    if live:
        _check_live(a.input, cfg.reader, source.describe(), r.stats)
    if not r.results:
        err.print(
            f"lidarnn odometry: error: no frame to register in {a.input} "
            f"({r.frames_read} read, {r.skipped_incomplete} incomplete)"
        )
        return EXIT_ERROR
    evaluation.write_trajectory(a.output, r.stamps_ns, r.poses, a.format)
    flags = r.flag_counts()
    summary = {
        "input": str(a.input),
        "frames": len(r.results),
        "flagged": sum(flags.values()),
        "flags": flags,
        "reprojected": r.reprojected,
        "skipped_incomplete": r.skipped_incomplete,
        "bases": sum(x.base for x in r.results),
        "wall_s": r.wall_s,
        "fps": len(r.results) / r.wall_s if r.wall_s else 0.0,
        "stages_ms": r.stage_table(),
        "period_ms": r.period_ms,
        "latency_ms": {
            "p50": float(np.median(r.latency_ms)),
            "p99": float(np.percentile(r.latency_ms, 99)),
        },
        "deadline_misses": r.deadline_misses(),
        "cache": r.cache,
        "config": r.config,
        "trajectory": str(a.output),
    }
    if prior is not None:
        summary["prior"] = {"file": str(a.prior), "guessed": r.guessed, "unguessed": r.unguessed}
    if getattr(source, "grid", None) is not None:  # a point-cloud sequence
        summary["grid"] = _sequence_summary(source, err)
    if gt is not None:
        summary["accuracy"] = evaluation.evaluate(r.stamps_ns, r.poses, *gt)
    if a.plot:
        pipeline.plot(a.plot, r, gt, title=str(a.input))
        summary["plot"] = str(a.plot)
    if a.results:
        summary["results"] = a.results
        evaluation.write_results(
            a.results, evaluation.results_name(a.input), r.stamps_ns, r.poses, r.config, summary, gt
        )
    if a.json:
        print(json.dumps(summary, indent=2))
        return _check_flagged(summary, err)
    t = Table(
        title=f"per-stage time, ms per frame ({len(r.results)} frames, engine {r.config['engine']})"
    )
    for c in ("stage", "median", "p99", "mean"):
        t.add_column(c, justify="right" if c != "stage" else "left")
    for stage, v in summary["stages_ms"].items():
        t.add_row(stage, f"{v['median']:.3f}", f"{v['p99']:.3f}", f"{v['mean']:.3f}")
    con = Console()
    con.print(t)
    con.print(
        f"{summary['frames']} frames ({summary['flagged']} flagged, "
        f"{summary['skipped_incomplete']} incomplete skipped), {summary['bases']} became "
        f"bases; {summary['fps']:.1f} frames/s; latency p50 "
        f"{summary['latency_ms']['p50']:.1f} ms, p99 {summary['latency_ms']['p99']:.1f} ms; "
        f"{summary['deadline_misses']} over the {r.period_ms:.1f} ms sensor period"
    )
    c = r.cache
    con.print(
        f"frame cache: {c['allocated_bytes'] / 2**20:.1f} MiB allocated of "
        f"{c['budget_bytes'] / 2**20:.0f} MiB ({c['slots']} slots of "
        f"{c['slot_bytes'] / 2**10:.0f} KiB), {c['bases']} bases"
    )
    if prior is not None:
        con.print(
            f"prior {a.prior}: {r.guessed} frames guessed from it, {r.unguessed} outside it "
            f"(predicted)"
        )
    if gt is not None:
        con.print(
            "\n".join(evaluation.accuracy_lines(summary["accuracy"], a.ground_truth)),
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
    for x in r.results:
        if not x.ok:
            err.print(f"frame {x.frame_index}: flagged: {x.flag}")
    if r.reprojected:
        con.print(f"{r.reprojected} frames re-projected onto the first frame's grid")
    con.print(
        f"trajectory ({a.format}) -> {a.output}"
        + (f"; plot -> {a.plot}" if a.plot else "")
        + (f"; results -> {a.results}" if a.results else "")
    )
    return _check_flagged(summary, err)


def _sequence_summary(stream, err) -> dict:
    """A sequence's grid and losses for the odometry summary; over 2 % of the points without a
    cell is a warning on stderr."""
    from .sequence import DROPPED_WARNING_FRACTION, dropped_fraction

    st, inf = stream.stats(), stream.info()
    out = {k: inf.get(k) for k in ("rings", "columns", "ring_source", "stamp_source")}
    out.update({k: st[k] for k in ("points", "points_dropped", "points_invalid", "bad_clouds")})
    if dropped_fraction(st) > DROPPED_WARNING_FRACTION:
        err.print(
            f"warning: {st['points_dropped']} of {st['points_in'] - st['points_invalid']} "
            f"points ({dropped_fraction(st):.1%}) found no cell of the {out['rings']} x "
            f"{out['columns']} grid; --columns or --rings may fit the sensor better"
        )
    for problem in stream.problems[:20]:
        err.print(f"skipped: {problem}")
    return out


def _check_flagged(summary: dict, err) -> int:
    """A run that flags more than a tenth of its frames fails (exit 2), its reasons counted:
    its trajectory is mostly predicted, not measured."""
    if summary["flagged"] <= MAX_FLAGGED_FRACTION * summary["frames"]:
        return EXIT_OK
    reasons = "; ".join(
        f"{n} x {why}" for why, n in sorted(summary["flags"].items(), key=lambda kv: -kv[1])
    )
    err.print(
        f"lidarnn odometry: error: {summary['flagged']} of {summary['frames']} frames "
        f"flagged (over {MAX_FLAGGED_FRACTION:.0%}): {reasons}; the trajectory written is "
        f"mostly predicted"
    )
    return EXIT_ERROR


def build_parser() -> argparse.ArgumentParser:
    from . import __version__, _core

    p = argparse.ArgumentParser(
        prog="lidarnn",
        description=(
            "Nearest-neighbour search for 3-D LiDAR scan matching: decode sensor captures into "
            "organized frames, simulate an RS-16, run LiDAR odometry, benchmark the engines."
        ),
    )
    p.add_argument(
        "--version", action="version", version=f"lidarnn {__version__} (core {_core.__version__})"
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser(
        "info",
        help="summarise a capture: sensor, packets, frames, warnings",
        description="Read a capture and print what it holds.",
    )
    s.add_argument("input", help=_INPUT_HELP)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    _add_reader_options(s)
    s.set_defaults(func=cmd_info)

    s = sub.add_parser(
        "decode",
        help="decode a capture into point-cloud files",
        description="Decode every frame of a capture into files.",
    )
    s.add_argument("input", help=_INPUT_HELP)
    s.add_argument(
        "-o",
        "--output",
        required=True,
        help="output directory (one file per frame), or .npz file with --archive",
    )
    s.add_argument(
        "--format",
        choices=["pcd", "ply", "bin", "npz"],
        default="pcd",
        help="file format per frame (pcd: binary PCD; bin: KITTI; npz: whole grids)",
    )
    s.add_argument(
        "--archive", action="store_true", help="write all frames into one .npz archive instead"
    )
    _add_reader_options(s)
    s.set_defaults(func=cmd_decode)

    s = sub.add_parser(
        "simulate",
        help="write a simulated RS-16 capture or point-cloud sequence",
        description="Ray-cast a scene along a trajectory: write real RS-16 "
        "MSOP + DIFOP packets into a pcap, or a spinning LiDAR's "
        "unorganized scans with exact poses (KITTI odometry folder, "
        "or PCD files as the ROS velodyne driver writes them).",
    )
    s.add_argument(
        "-o", "--output", required=True, help="pcap file to write; a folder for kitti / pcd"
    )
    s.add_argument(
        "--format",
        choices=["pcap", "kitti", "pcd"],
        default="pcap",
        help="pcap (RS-16 packets, default), kitti (velodyne/*.bin, times.txt, "
        "poses.txt, poses_tum.txt) or pcd (<stamp_ns>.pcd, poses_tum.txt)",
    )
    s.add_argument("--frames", type=int, default=10, help="revolutions (default 10)")
    s.add_argument("--rpm", type=float, default=600, help="300, 600 (default) or 1200")
    s.add_argument("--dual", action="store_true", help="pcap: dual-return mode")
    s.add_argument(
        "--beams",
        help="kitti / pcd: vlp16, hdl32, hdl64 (default), os128, or N: N "
        "beams evenly over -15..+15 deg fired together",
    )
    s.add_argument(
        "--columns",
        type=_positive(int),
        help="kitti / pcd: columns per revolution (default by --beams: 1800, 2170, "
        "2000, 2048; N beams 2048)",
    )
    s.add_argument(
        "--order",
        choices=["laser", "firing", "elevation"],
        help="kitti / pcd: point order (default laser for kitti, firing for pcd)",
    )
    s.add_argument("--no-ring-field", action="store_true", help="pcd: no ring field")
    s.add_argument("--no-time-field", action="store_true", help="pcd: no per-point time field")
    s.add_argument("--scene", default="street", choices=["street", "room"])
    s.add_argument("--speed-mps", type=float, default=5.0, help="speed, m/s (default 5)")
    s.add_argument("--yaw-rate-dps", type=float, default=0.0, help="yaw rate, deg/s (default 0)")
    s.add_argument("--noise-m", type=float, default=0.0, help="range noise sigma, m")
    for old, new in (
        ("--speed", "speed_mps"),
        ("--yaw-rate", "yaw_rate_dps"),
        ("--noise", "noise_m"),
    ):
        s.add_argument(old, type=float, dest=new, action=_Renamed, help=argparse.SUPPRESS)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--tum", help="also write the ground-truth poses (TUM format) here")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser(
        "odometry",
        help="estimate the sensor's trajectory (decode -> ICP)",
        description="Register every frame against the base frames (cache -> pose "
        "transform -> NN search -> ICP -> base decision) and write "
        "the trajectory; prints a per-stage timing table.",
    )
    s.add_argument("input", nargs="?", help=_INPUT_HELP)
    s.add_argument("-o", "--output", help="trajectory file to write (required)")
    s.add_argument(
        "--format",
        choices=["tum", "kitti"],
        default="tum",
        help="trajectory format (TUM: stamp tx ty tz qx qy qz qw; KITTI: 3 x 4)",
    )
    s.add_argument(
        "--cache-mib", type=_positive(float), help="frame cache budget, MiB (--cache-bytes in MiB)"
    )
    s.add_argument(
        "--ground-truth",
        help="TUM or KITTI pose file (told apart by its columns) to "
        "evaluate against: APE, RPE as evo computes them, KITTI "
        "segment errors over 100-800 m",
    )
    s.add_argument(
        "--calib",
        help="KITTI calib.txt (its Tr line): turns a KITTI ground truth, "
        "camera poses, into LiDAR poses",
    )
    s.add_argument(
        "--results",
        metavar="DIR",
        help="also write a results folder like KISS-ICP's: "
        "NAME_poses_tum.txt / _kitti.txt, stamps, "
        "config, summary (NAME: the input's)",
    )
    s.add_argument(
        "--prior",
        help="TUM file of sensor poses from another source (wheel odometry, "
        "IMU, GNSS; any world frame): each frame starts from the last "
        "pose moved by its motion, instead of the prediction",
    )
    s.add_argument("--plot", help="PNG: trajectory top view, stage times, NN distances")
    s.add_argument("--max-frames", type=int, help="stop after this many frames")
    s.add_argument("--json", action="store_true", help="print a JSON summary instead")
    s.add_argument(
        "--dump-config",
        action="store_true",
        help="print the effective config (--config file and flags) as YAML and exit",
    )
    _add_reader_options(s)
    add_option_flags(s, "odometry")
    s.set_defaults(func=cmd_odometry)

    s = sub.add_parser(
        "bench",
        help="benchmarks (conversion kernels, decoding, NN engines)",
        description="Measure kernels, decoders and NN engines on this machine, "
        "peers in the same run.",
    )
    s.add_argument("what", choices=["convert", "decode", "nn"])
    s.add_argument(
        "--frame-points",
        choices=["14400", "28800", "both"],
        default="both",
        help="nn: query frame size (16 x 900 or 16 x 1800)",
    )
    s.add_argument(
        "--source",
        choices=["sim", "real", "all"],
        default="all",
        help="nn: simulated drive, real captures moved by known motions, or both",
    )
    s.add_argument("--reps", type=int, default=5, help="nn: repetitions (medians and min)")
    s.add_argument("--threads", type=int, default=2, help="nn: also measure with this many")
    s.add_argument("--max-distance-m", type=float, help="nn: cut-off, m")
    s.add_argument(
        "--max-distance", type=float, dest="max_distance_m", action=_Renamed, help=argparse.SUPPRESS
    )
    s.add_argument("--no-peers", action="store_true", help="nn: lidarnn engines only")
    s.add_argument("--plot", help="nn: histogram of computations per query (PNG, one per workload)")
    s.add_argument("--input", help="capture for 'decode' (default: a simulated one)")
    s.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    s.add_argument("--json", action="store_true", help="print a JSON list of rows")
    s.set_defaults(func=cmd_bench)

    from . import hw

    hw.add_parser(sub)
    return p


def issue_tracker() -> str:
    """Where to report a bug: the package's Issues URL if its metadata has one."""
    from importlib import metadata

    try:
        urls = metadata.metadata("lidarnn").get_all("Project-URL") or []
    except metadata.PackageNotFoundError:
        urls = []
    for entry in urls:
        label, _, url = entry.partition(",")
        if label.strip().lower() in ("issues", "bug tracker", "tracker"):
            return url.strip()
    return "the lidarnn issue tracker"


def main(argv: Sequence[str] | None = None) -> int:
    """Runs one subcommand. A user error (lidarnn.Error, a ValueError from bad input, an OSError
    of a file) is one line on stderr and exit 2; anything else is a bug: its traceback, a line
    asking to report it, exit 1."""
    p = build_parser()
    a = p.parse_args(argv)
    from . import Error, __version__

    try:
        return a.func(a)
    except KeyboardInterrupt:
        return 130
    except (Error, ValueError, OSError) as e:
        print(f"lidarnn {a.command}: error: {e}", file=sys.stderr)
        return EXIT_ERROR
    except Exception:
        traceback.print_exc()
        print(
            f"lidarnn {a.command}: internal error: this is a bug in lidarnn {__version__}; "
            f"please report it, with the command and the traceback above, at {issue_tracker()}",
            file=sys.stderr,
        )
        return EXIT_BUG


if __name__ == "__main__":
    sys.exit(main())
