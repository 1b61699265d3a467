"""The ``lidarnn`` command line: one entry point, one subcommand per task."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from typing import Sequence

import lidarnn.nn

EXIT_OK, EXIT_ERROR, EXIT_USAGE = 0, 2, 64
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


def _add_reader_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("decoder options")
    g.add_argument("--sensor", default="auto", help="sensor model or 'auto' (default)")
    g.add_argument("--split-deg", type=float, help="azimuth where frames start (default 0)")
    g.add_argument("--calibration", dest="calibration_file", help="vendor angle.csv")
    g.add_argument(
        "--resolution",
        dest="distance_resolution_m",
        type=float,
        help="distance unit in metres (RS-16: 0.005; old firmware 0.01)",
    )
    g.add_argument(
        "--time-source",
        choices=["sensor", "capture"],
        help="per-point time from the packet clock (default) or capture time",
    )
    g.add_argument("--msop-port", type=int, help="data port (-1: any)")
    g.add_argument("--difop-port", type=int, help="info port")
    g.add_argument("--min-range", dest="min_range_m", type=float, help="range gate, metres")
    g.add_argument("--max-range", dest="max_range_m", type=float, help="range gate, metres")
    g.add_argument(
        "--user-layer",
        dest="user_layer_bytes",
        type=int,
        help="bytes before the payload in each UDP datagram",
    )
    g.add_argument(
        "--tail-layer", dest="tail_layer_bytes", type=int, help="bytes after the payload"
    )
    g.add_argument("--sensor-address", help="udp://: accept packets only from this IPv4 address")
    g.add_argument(
        "--timeout",
        dest="timeout_s",
        type=float,
        help="udp://: stop after this many seconds without a packet",
    )
    g.add_argument("--msg-dir", help="ROS 2 bags: folder with the .msg definitions")
    g.add_argument("--topic", help="ROS 2 bags: the packet or PointCloud2 topic")
    g = p.add_argument_group("point-cloud sequence options (folders, globs, PointCloud2 bags)")
    g.add_argument(
        "--rings",
        type=_positive(int),
        help="rows of the grid (default: ring field, laser order or elevations)",
    )
    g.add_argument(
        "--columns",
        type=_positive(int),
        help="columns of the grid (default: from the azimuth step)",
    )
    g.add_argument(
        "--vertical-angles",
        dest="vertical_angles",
        metavar="FILE",
        help="the lasers' elevations, deg, one per line (e.g. a vendor angle.csv)",
    )
    g.add_argument(
        "--period",
        dest="period_s",
        type=_positive(float),
        help="frame period, s, when the scans carry no stamp (default 0.1)",
    )


_PACKET_KEYS = [
    "split_deg",
    "calibration_file",
    "distance_resolution_m",
    "time_source",
    "msop_port",
    "difop_port",
    "min_range_m",
    "max_range_m",
    "user_layer_bytes",
    "tail_layer_bytes",
    "sensor_address",
    "timeout_s",
    "msg_dir",
    "topic",
]
# option -> its flag, where the two are spelled differently
_FLAGS = {
    "calibration_file": "--calibration",
    "distance_resolution_m": "--resolution",
    "min_range_m": "--min-range",
    "max_range_m": "--max-range",
    "user_layer_bytes": "--user-layer",
    "tail_layer_bytes": "--tail-layer",
    "timeout_s": "--timeout",
    "period_s": "--period",
}
_CLOUD_KEYS = ["split_deg", "topic", "rings", "columns", "vertical_angles", "period_s"]


def _reader_options(a: argparse.Namespace) -> dict:
    """The options given, for the kind of source the input is (packets or point clouds); one
    that applies to the other kind only is a usage error, raised by lidarnn.open."""
    from .io import source_kind

    kind = source_kind(a.input, a.topic)
    keys = _PACKET_KEYS if kind == "packets" else _CLOUD_KEYS
    given = {
        k: getattr(a, k) for k in set(_PACKET_KEYS + _CLOUD_KEYS) if getattr(a, k, None) is not None
    }
    wrong = sorted(set(given) - set(keys))
    if wrong:
        flags = ", ".join(_FLAGS.get(k, "--" + k.replace("_", "-")) for k in wrong)
        what = "packet captures" if kind != "packets" else "point-cloud sequences"
        raise TypeError(
            f"{flags}: only for {what}; {a.input} is "
            f"{'a point-cloud sequence' if kind != 'packets' else 'a packet capture'}"
        )
    return given


def _check_live(a: argparse.Namespace, describe: str, st: dict) -> None:
    """A live run that decoded no data packet is an error (exit 2), in one line saying what
    arrived and why none of it decoded, instead of an empty result."""
    if not str(a.input).startswith("udp://") or st.get("data_packets", 0) > 0:
        return
    from . import Error

    if not st.get("records", 0):
        wait = f" in {a.timeout_s:g} s" if a.timeout_s else ""
        raise Error(f"{describe}: no UDP datagram arrived{wait}")
    why = {
        "udp_rejected_source": f"not from --sensor-address {a.sensor_address}",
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

    r = info(a.input, sensor=a.sensor, **_reader_options(a))
    _check_live(a, r["describe"], r["counters"])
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

    stream = open_source(a.input, sensor=a.sensor, **_reader_options(a))
    out = Path(a.output)
    n = 0
    with _progress() as prog:
        task = prog.add_task("decoding frames", total=None)
        if a.archive:
            frames = list(stream)
            _check_live(a, stream.describe(), stream.stats())
            formats.write_archive(out, frames)
            n = len(frames)
        else:
            out.mkdir(parents=True, exist_ok=True)
            for f in stream:
                formats.write_frame(out / f"frame_{f.index:06d}.{a.format}", f, a.format)
                n += 1
                prog.update(task, advance=1)
    st = stream.stats()
    _check_live(a, stream.describe(), st)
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
            speed_mps=a.speed,
            yaw_rate_dps=a.yaw_rate,
            seed=a.seed,
            noise_m=a.noise,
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
        speed_mps=a.speed,
        yaw_rate_dps=a.yaw_rate,
        seed=a.seed,
        noise_m=a.noise,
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
            w, reps=a.reps, threads=threads, peers=not a.no_peers, max_distance=a.max_distance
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

    config = {
        "engine": a.engine,
        "max_bases": a.max_bases,
        "voxel_m": a.voxel,
        "max_correspondence_m": a.max_correspondence,
        "deskew": not a.no_deskew,
        "threads": a.threads,
    }
    if a.metric is not None:  # else the run's choice (point to point for ring-less clouds)
        config["metric"] = a.metric
    if a.cache_mib is not None:
        config["cache_bytes"] = int(a.cache_mib * 2**20)
    gt = evaluation.load_ground_truth(a.ground_truth, a.calib)
    prior = pipeline.Prior(*evaluation.read_tum(a.prior)) if a.prior else None
    err = Console(stderr=True)
    live = str(a.input).startswith("udp://")  # opened here to say at the end what arrived
    options = _reader_options(a)
    source = open_source(a.input, a.sensor, **options)
    with _progress() as prog:
        task = prog.add_task("registering frames", total=None)
        try:
            r = pipeline.run(
                source,
                config,
                sensor=a.sensor,
                reader_options=options,
                complete_only=not a.include_incomplete,
                max_frames=a.max_frames,
                on_frame=lambda _: prog.update(task, advance=1),
                prior=prior,
            )
        except KeyboardInterrupt:  # live mode: Ctrl-C ends the run, nothing is written
            return 130
    if live:
        _check_live(a, source.describe(), r.stats)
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
    t = Table(title=f"per-stage time, ms per frame ({len(r.results)} frames, engine {a.engine})")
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
    s.add_argument("--speed", type=float, default=5.0, help="m/s (default 5)")
    s.add_argument("--yaw-rate", type=float, default=0.0, help="deg/s (default 0)")
    s.add_argument("--noise", type=float, default=0.0, help="range noise sigma, m")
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
    s.add_argument("input", help=_INPUT_HELP)
    s.add_argument("-o", "--output", required=True, help="trajectory file to write")
    s.add_argument(
        "--format",
        choices=["tum", "kitti"],
        default="tum",
        help="trajectory format (TUM: stamp tx ty tz qx qy qz qw; KITTI: 3 x 4)",
    )
    s.add_argument(
        "--engine",
        choices=lidarnn.nn.ENGINES,
        default=lidarnn.nn.ENGINES[0],
        help=f"NN engine (default {lidarnn.nn.ENGINES[0]})",
    )
    s.add_argument(
        "--metric",
        choices=["point_to_plane", "point_to_point"],
        help="ICP metric (default point_to_plane; point_to_point for clouds without rings)",
    )
    s.add_argument(
        "--max-bases", type=_positive(int), default=5, help="base frames searched (default 5)"
    )
    s.add_argument(
        "--voxel",
        type=float,
        default=1.0,
        help="query subsampling voxel, m (0: every point; default 1)",
    )
    s.add_argument(
        "--max-correspondence",
        type=_positive(float),
        default=1.0,
        help="final ICP cut-off, m (default 1)",
    )
    s.add_argument("--no-deskew", action="store_true", help="do not undo motion within a sweep")
    s.add_argument(
        "--threads", type=_positive(int), default=1, help="NN search threads (default 1)"
    )
    s.add_argument(
        "--cache-mib", type=_positive(float), help="frame cache budget, MiB (default 2048)"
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
    s.add_argument(
        "--include-incomplete",
        action="store_true",
        help="also register partial revolutions (first and last)",
    )
    s.add_argument("--json", action="store_true", help="print a JSON summary instead")
    _add_reader_options(s)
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
    s.add_argument("--max-distance", type=float, help="nn: cut-off in metres")
    s.add_argument("--no-peers", action="store_true", help="nn: lidarnn engines only")
    s.add_argument("--plot", help="nn: histogram of computations per query (PNG, one per workload)")
    s.add_argument("--input", help="capture for 'decode' (default: a simulated one)")
    s.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    s.add_argument("--json", action="store_true", help="print a JSON list of rows")
    s.set_defaults(func=cmd_bench)

    from . import hw

    hw.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    from . import Error

    try:
        return a.func(a)
    except (Error, OSError, TypeError, ValueError, RuntimeError) as e:
        print(f"lidarnn {a.command}: error: {e}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
