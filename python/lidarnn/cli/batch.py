"""``lidarnn batch``: many recordings' odometry on Ray, one task per recording (lidarnn.batch)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from ._common import EXIT_ERROR, EXIT_OK, UsageError, positive
from .options import add_option_flags, add_reader_options, run_config


def cmd_batch(a: argparse.Namespace) -> int:
    from .. import batch
    from ._common import console

    cfg = run_config(a)
    if a.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {a.retries}")
    err = console(stderr=True)
    with _BatchProgress() as progress:
        summary = batch.run(
            a.inputs,
            a.output,
            workers=a.workers,
            address=a.address,
            config=cfg,
            retries=a.retries,
            resume=a.resume,
            ground_truth=a.ground_truth,
            on_progress=progress.show,
        )
    if a.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_table(summary)
    failed = summary["failed"] + summary["flagged"]
    if failed:
        why = "; ".join(
            f"{r['name']}: {r['error']}"
            for r in summary["recordings"]
            if r["status"] in ("failed", "flagged")
        )
        err.print(
            f"lidarnn batch: error: {len(failed)} of {summary['total']} recordings failed ({why})",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
        return EXIT_ERROR
    return EXIT_OK


class _BatchProgress:
    """The batch's progress on stderr: a live line on a terminal, else a line every 5 s."""

    EVERY_S = 5.0

    def __init__(self):
        self._status = None
        self._last = time.monotonic()

    def __enter__(self) -> "_BatchProgress":
        if sys.stderr.isatty():
            from rich.console import Console

            self._status = Console(stderr=True).status("batch: starting Ray")
            self._status.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._status is not None:
            self._status.__exit__(*exc)

    def show(self, p: dict) -> None:
        eta = "" if p["eta_s"] is None else f", about {p['eta_s']:.0f} s left"
        line = (
            f"batch: {p['done']} done, {p['running']} running, {p['failed']} failed of "
            f"{p['total']} recordings; {p['frames']} frames, {p['fps']:.1f} frames/s{eta}"
        )
        if self._status is not None:
            self._status.update(line)
        elif time.monotonic() - self._last >= self.EVERY_S:
            self._last = time.monotonic()
            print(line, file=sys.stderr, flush=True)


def _print_table(summary: dict) -> None:
    from rich.table import Table

    from ._common import console

    t = Table(title=f"lidarnn batch: {summary['total']} recordings")
    for c in ("recording", "status", "frames", "flagged", "fps", "ATE m", "attempts", "error"):
        t.add_column(c, justify="left" if c in ("recording", "status", "error") else "right")
    for r in summary["recordings"]:
        t.add_row(
            r["name"],
            r["status"],
            _cell(r["frames"], "{}"),
            _cell(r["flagged"], "{}"),
            _cell(r["fps"], "{:.1f}"),
            _cell(r["ate_m"], "{:.3f}"),
            str(r["attempts"]),
            r["error"] or r["ground_truth_error"] or "",
        )
    con = console()
    con.print(t)
    con.print(
        f"{summary['ok']} ok, {len(summary['flagged'])} flagged, {len(summary['failed'])} "
        f"failed, {len(summary['skipped'])} skipped (--resume); {summary['frames']} frames in "
        f"{summary['wall_s']:.1f} s, Ray's start {summary['ray_start_s']:.1f} s of it "
        f"({summary['frames_per_s']:.1f} frames/s, {summary['recordings_per_min']:.1f} "
        f"recordings/min after it)"
    )


def _cell(v, fmt: str) -> str:
    return "" if v is None else fmt.format(v)


def add_parser(sub) -> None:
    s = sub.add_parser(
        "batch",
        help="odometry of many recordings on Ray (a local instance or a cluster)",
        description="Run `lidarnn odometry` on every input, one Ray task per recording, and "
        "write each one's results folder (OUT_DIR/NAME/: NAME_poses_tum.txt, _poses_kitti.txt, "
        "_stamps.txt, _config.yaml, _summary.json) and OUT_DIR/summary.json. Inputs must be "
        "paths every worker can read. Each recording runs on one thread unless --threads says "
        "more. Exit 2 if any recording failed.",
    )
    s.add_argument("inputs", nargs="+", metavar="INPUT", help="recordings: anything odometry reads")
    s.add_argument("-o", "--output", required=True, metavar="OUT_DIR", help="results folder")
    s.add_argument(
        "--workers",
        type=positive(int),
        help="recordings at once (default: the machine's cores; on a cluster, its CPUs)",
    )
    s.add_argument(
        "--address",
        help="join a running Ray cluster (auto, ray://HOST:10001, or the head's HOST:6379) "
        "instead of starting a local one",
    )
    s.add_argument(
        "--retries",
        type=int,
        default=1,
        help="runs again a recording that failed (its error, or its worker lost) this many times",
    )
    s.add_argument(
        "--resume",
        action="store_true",
        help="skip the recordings whose results in OUT_DIR are complete (same input, same config)",
    )
    s.add_argument(
        "--ground-truth",
        metavar="DIR",
        help="a folder of NAME.txt poses (TUM or KITTI) to evaluate each recording against",
    )
    s.add_argument("--json", action="store_true", help="print the JSON summary instead")
    add_reader_options(s)
    add_option_flags(s, "odometry")
    s.set_defaults(func=cmd_batch)
