"""``lidarnn odometry``: the sensor's trajectory (decode -> ICP), its stage times and accuracy."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ._common import EXIT_ERROR, EXIT_OK, INPUT_HELP, Progress, UsageError, positive
from .options import add_option_flags, add_reader_options, check_decoded, reader_options, run_config

#: Share of flagged frames above which an odometry run fails (exit 2).
MAX_FLAGGED_FRACTION = 0.1


def cmd_odometry(a: argparse.Namespace) -> int:
    from ._common import console

    from .. import evaluation, pipeline

    cfg = run_config(a)
    if a.dump_config:
        from ..config import dump

        print(dump(cfg), end="")
        return EXIT_OK
    if a.input is None or a.output is None:
        raise UsageError(
            "an input and -o/--output are needed (only --dump-config runs without them)"
        )
    gt = evaluation.load_ground_truth(a.ground_truth, a.calib)
    prior = pipeline.Prior(*evaluation.read_tum(a.prior)) if a.prior else None
    err = console(stderr=True)
    source, r = _run(a, cfg, prior)
    if r is None:  # live mode: Ctrl-C ended the run, nothing is written
        return 130
    if str(a.input).startswith("udp://"):
        unknown = source.unknown_traffic() if hasattr(source, "unknown_traffic") else {}
        check_decoded(a.input, cfg.reader, source.describe(), r.stats, unknown)
    if not r.results:
        err.print(
            f"lidarnn odometry: error: no frame to register in {a.input} "
            f"({r.frames_read} read, {r.skipped_incomplete} incomplete)"
        )
        return EXIT_ERROR
    evaluation.write_trajectory(a.output, r.stamps_ns, r.poses, a.format)
    summary = _summary(a, r, source, prior, gt, err)
    if a.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_summary(a, r, summary, prior, gt, err)
    return _check_flagged(summary, err)


def _odometry_options(cfg) -> dict:
    """The odometry options set (not at their default); the metric also when given at its
    default, else the run chooses (point to point for clouds without rings)."""
    config = cfg.odometry.changed()
    if "odometry.metric" in cfg.given:
        config["metric"] = cfg.odometry.metric
    return config


def _run(a: argparse.Namespace, cfg, prior):
    """Opens the source (here, to say at the end what a live one received) and runs the
    odometry over it: (source, pipeline.Run), the run None if Ctrl-C ended it."""
    source, options = open_input(a.input, cfg)
    with Progress("registering frames", fraction=getattr(source, "progress", None)) as prog:
        with RunOutputs(a) as outputs:
            try:
                r = register(
                    source,
                    options,
                    cfg,
                    max_frames=a.max_frames,
                    on_frame=lambda _: prog.advance(),
                    on_match=outputs.on_match if outputs.active else None,
                    prior=prior,
                )
            except KeyboardInterrupt:
                return source, None
    return source, r


def open_input(input, cfg):
    """The input's source under a RunConfig and the reader options it was opened with."""
    from ..io import open as open_source

    options = reader_options(input, cfg)
    return open_source(input, cfg.reader.sensor, **options), options


def register(
    source, options: dict, cfg, *, max_frames=None, on_frame=None, on_match=None, prior=None
):
    """``lidarnn odometry``'s registration of an opened source (also each task of ``lidarnn
    batch``, so that both give the same poses): a pipeline.Run."""
    from .. import pipeline

    return pipeline.run(
        source,
        _odometry_options(cfg),
        sensor=cfg.reader.sensor,
        reader_options=options,
        complete_only=not cfg.odometry.include_incomplete,
        max_frames=max_frames,
        on_frame=on_frame,
        on_match=on_match,
        prior=prior,
    )


class RunOutputs:
    """What --mcap, --view and --rerun ask for, fed each registered frame; each frame's query
    details are dropped once shown and written, so the run's memory stays flat."""

    BASE_POINT_STRIDE = 4  # a base frame's points shown: every 4th (the view stays light)

    def __init__(self, a: argparse.Namespace):
        self.active = bool(a.mcap or a.view or a.rerun)
        self.bag = self.view = None
        self.colour_by = a.colour_by
        self.bases: dict[int, tuple] = {}  # frame index -> (T_world_base, points)
        if a.mcap:
            from ..run_bag import RunBag

            self.bag = RunBag(a.mcap, sensor_frame=a.frame_id)
        if a.view or a.rerun:
            from ..viewer import View

            self.view = View(f"odometry {Path(a.input).name}", path=a.rerun, spawn=a.view)

    def on_match(self, frame, res) -> None:
        if self.bag is not None:
            self.bag.add(frame, res)
        if self.view is not None:
            self._show(frame, res)
        for k in ("query_xyz_m", "query_base", "query_computations", "query_dist_m"):
            setattr(res, k, None)
        res.deskewed_xyz_m = None

    def _show(self, frame, res) -> None:
        if res.base:
            pts = frame.points()[:: self.BASE_POINT_STRIDE]
            self.bases[int(frame.index)] = (res.T_world_sensor, pts)
        current = [int(i) for i in (res.base_frames if res.base_frames is not None else [])]
        for k in set(self.bases) - set(current) - {int(frame.index)}:
            del self.bases[k]  # dropped from the cache
        shown = [(k, *self.bases[k]) for k in current if k in self.bases]
        self.view.odometry(
            frame,
            res.T_world_sensor,
            res.ms,
            res.query_xyz_m,
            res.query_base,
            res.query_computations,
            shown,
            self.colour_by,
        )

    def __enter__(self) -> "RunOutputs":
        return self

    def __exit__(self, *exc) -> None:
        if self.bag is not None:
            self.bag.close()
        if self.view is not None:
            self.view.close()


def _summary(a: argparse.Namespace, r, source, prior, gt, err) -> dict:
    """The run's summary (what --json prints), with the accuracy, plot and results folder
    when asked for (written here)."""
    from .. import evaluation, pipeline

    summary = summarize(a.input, r, source, gt, err, trajectory=a.output)
    if prior is not None:
        summary["prior"] = {"file": str(a.prior), "guessed": r.guessed, "unguessed": r.unguessed}
    if a.plot:
        summary["plot"] = str(pipeline.plot(a.plot, r, gt, title=str(a.input)))
    if a.results:
        summary["results"] = a.results
        evaluation.write_results(
            a.results, evaluation.results_name(a.input), r.stamps_ns, r.poses, r.config, summary, gt
        )
    return summary


def summarize(input, r, source, gt, err, trajectory=None) -> dict:
    """A registered input's summary: frames, flags, bases, times, cache, config, the grid of a
    point-cloud sequence and the accuracy against ``gt`` (what the results folder's
    <name>_summary.json holds)."""
    from .. import evaluation

    flags = r.flag_counts()
    summary = {
        "input": str(input),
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
        "trajectory": None if trajectory is None else str(trajectory),
    }
    if getattr(source, "grid", None) is not None:  # a point-cloud sequence
        summary["grid"] = _sequence_summary(source, err)
    if gt is not None:
        summary["accuracy"] = evaluation.evaluate(r.stamps_ns, r.poses, *gt)
    return summary


def _print_summary(a: argparse.Namespace, r, summary: dict, prior, gt, err) -> None:
    """The stage table and the run's summary lines; flagged frames on stderr."""
    from ._common import console
    from rich.table import Table

    from .. import evaluation

    t = Table(
        title=f"per-stage time, ms per frame ({len(r.results)} frames, engine {r.config['engine']})"
    )
    for c in ("stage", "median", "p99", "mean"):
        t.add_column(c, justify="right" if c != "stage" else "left")
    for stage, v in summary["stages_ms"].items():
        t.add_row(stage, f"{v['median']:.3f}", f"{v['p99']:.3f}", f"{v['mean']:.3f}")
    con = console()
    con.print(t)
    con.print(
        f"{summary['frames']} frame{'s' if summary['frames'] != 1 else ''} "
        f"({summary['flagged']} flagged, "
        f"{summary['skipped_incomplete']} incomplete skipped), {summary['bases']} "
        f"base{'s' if summary['bases'] != 1 else ''}; {summary['fps']:.1f} frames/s; latency p50 "
        f"{summary['latency_ms']['p50']:.1f} ms, p99 {summary['latency_ms']['p99']:.1f} ms; "
        + (
            f"{summary['deadline_misses']} over the {r.period_ms:.1f} ms sensor period"
            if r.period_ms
            else "no sensor period (fewer than two frame stamps)"
        )
    )
    c = r.cache
    con.print(
        f"frame cache: {c['allocated_bytes'] / 2**20:.1f} MiB allocated of "
        f"{c['budget_bytes'] / 2**20:.0f} MiB ({c['slots']} slots of "
        f"{c['slot_bytes'] / 2**10:.0f} KiB), {c['bases']} base{'s' if c['bases'] != 1 else ''}"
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
        + (f"; plot -> {summary['plot']}" if a.plot else "")
        + (f"; results -> {a.results}" if a.results else "")
    )


def _sequence_summary(stream, err) -> dict:
    """A sequence's grid and losses for the odometry summary; over 2 % of the points without a
    cell is a warning on stderr."""
    from ..sequence import DROPPED_WARNING_FRACTION, dropped_fraction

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


def add_parser(sub) -> None:
    s = sub.add_parser(
        "odometry",
        help="estimate the sensor's trajectory (decode -> ICP)",
        description="Register every frame against the base frames (cache -> pose "
        "transform -> NN search -> ICP -> base decision) and write "
        "the trajectory; prints a per-stage timing table.",
    )
    s.add_argument("input", nargs="?", help=INPUT_HELP)
    s.add_argument("-o", "--output", help="trajectory file to write (required)")
    s.add_argument(
        "--format",
        choices=["tum", "kitti"],
        default="tum",
        help="trajectory format (TUM: stamp tx ty tz qx qy qz qw; KITTI: 3 x 4)",
    )
    s.add_argument(
        "--cache-mib", type=positive(float), help="frame cache budget, MiB (--cache-bytes in MiB)"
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
    s.add_argument(
        "--mcap",
        metavar="FILE",
        help="write the run for Foxglove / RViz: the deskewed frames (PointCloud2), the poses "
        "(nav_msgs/Odometry and /tf, world -> sensor) and the NN correspondences (a .mcap file, "
        "or a bag folder)",
    )
    s.add_argument("--frame-id", default="sensor", help="--mcap: the sensor's frame_id")
    s.add_argument(
        "--view", action="store_true", help="show the run live in the Rerun viewer (rerun-sdk)"
    )
    s.add_argument("--rerun", metavar="RRD", help="record the run for the Rerun viewer (.rrd)")
    s.add_argument(
        "--colour-by",
        choices=["base", "computations"],
        default="base",
        help="--view / --rerun: colour each query by the base frame that answered it, or by "
        "its distance computations",
    )
    s.add_argument("--max-frames", type=int, help="stop after this many frames")
    s.add_argument("--json", action="store_true", help="print a JSON summary instead")
    s.add_argument(
        "--dump-config",
        action="store_true",
        help="print the effective config (--config file and flags) as YAML and exit",
    )
    add_reader_options(s)
    add_option_flags(s, "odometry")
    s.set_defaults(func=cmd_odometry)
