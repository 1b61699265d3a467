"""The ``lidarnn hw`` subcommands: the resource report and one frame through the RTL."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Optional

import numpy as np

from .. import _core
from .benches import end_to_end
from .depth import depth_report
from .design import CLOCK_HZ, FULL, params
from .frames import poses_at_frames, read_frames
from .synthesis import format_report, synthesize
from .tools import HwError, work_dir


def full_report(run: bool = False, out: Optional[Path] = None) -> dict:
    """The full 20 x 10 design's resource table and per-bank depths, read from out (default
    the build cache); synthesised afresh (30-40 minutes on 2 cores) only when run is set. With
    nothing cached and run not set: a HwError that says how to make it."""
    out = Path(out or work_dir() / "synth-full")
    cached = out / "report.json"
    if cached.exists() and not run:
        return json.loads(cached.read_text())
    if not run:
        raise HwError(
            f"no synthesis report in {out}: `lidarnn hw report --run` (or `make synth`) "
            "synthesises the full design with yosys, 30-40 minutes on 2 cores"
        )
    rep = synthesize(FULL, top="lidarnn_top", out=out)
    rep["stages"] = depth_report(out / "depth")
    cached.write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    return rep


def cli_report(a) -> int:
    """`lidarnn hw report`: the resource table (exit 1 if the design does not fit)."""
    rep = full_report(run=a.run, out=Path(a.out) if a.out else None)
    if a.json:
        print(
            json.dumps(
                {k: v for k, v in rep.items() if k != "cells"} | {"cells": rep["cells"]},
                indent=2,
                sort_keys=True,
            )
        )
    else:
        print(format_report(rep))
    return 0 if rep["fits"] else 1


def cli_simulate(a) -> int:
    """`lidarnn hw simulate`: the first BASES complete frames as bases, the next one as the query
    frame, through the model (and the RTL unless --simulator none)."""
    import tempfile

    if not 1 <= a.bases <= FULL["bases"]:
        raise ValueError(f"--bases must be 1..{FULL['bases']} (the array holds {FULL['bases']})")
    frames = read_frames(a.input, a.bases + 1)
    poses = [np.eye(4)] * len(frames)
    if a.tum:
        poses = poses_at_frames(a.tum, frames)
    prm = params(rows=a.rows, lanes=a.lanes)
    with tempfile.TemporaryDirectory() as tmp:
        vec = Path(a.vectors or tmp)
        e = end_to_end(
            frames[: a.bases],
            poses[: a.bases],
            frames[a.bases],
            poses[a.bases],
            vec,
            prm=prm,
            nnt_m=a.nnt_m,
            lookahead=a.lookahead,
            simulator=None if a.simulator == "none" else a.simulator,
        )
    s = e.summary() | {
        "input": str(a.input),
        "bases": a.bases,
        "nnt_m": a.nnt_m,
        "lookahead": a.lookahead,
        "rows": a.rows,
        "lanes": a.lanes,
        "brute_force_cycles": _core.hw_brute_force_cycles(
            prm, e.queries, max(len(f.valid[f.valid]) for f in frames[: a.bases])
        ),
    }
    if a.json:
        print(json.dumps(s, indent=2, sort_keys=True))
    else:
        _print_simulation(s, a)
    return 0 if not s["rtl_results_differ"] else 1


def _print_simulation(s: dict, a) -> None:
    """The summary of `lidarnn hw simulate` as lines for a person."""
    print(
        f"{s['queries']} queries against {a.bases} bases, {a.rows} x {a.lanes} array, "
        f"NNT {a.nnt_m} m, look-ahead {a.lookahead}"
    )
    print(
        f"cycles {s['cycles']} ({s['latency_ms_at_200MHz']:.3f} ms at 200 MHz; brute force "
        f"{s['brute_force_cycles']} = {s['brute_force_cycles'] / CLOCK_HZ * 1e3:.2f} ms)"
    )
    print(f"computations {s['computations']} ({s['computations_per_query']:.1f} per query)")
    if s["rtl_results_equal"] is not None:
        print(
            f"RTL ({a.simulator}) vs model: {s['rtl_results_equal']} of {s['queries']} results "
            f"equal bit for bit (ids, squared distances, counts, cycles); "
            f"{s['rtl_seconds']} s simulation"
        )


def add_parser(sub) -> None:
    """The `lidarnn hw` subcommand (registered by lidarnn.cli)."""
    from ..cli.options import Renamed  # the CLI imports this module: not at import time

    s = sub.add_parser(
        "hw",
        help="the hardware twin: synthesis report, RTL simulation",
        description="The paper's FPGA pipeline as RTL (hw/): resources from yosys "
        "and frames through the RTL simulation, held bit for bit "
        "against the C++ integer model.",
    )
    hs = s.add_subparsers(dest="hw_command", required=True, metavar="HW_COMMAND")
    r = hs.add_parser("report", help="resource table of the 20 x 10 design vs the XC7K325T")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.add_argument(
        "--run",
        action="store_true",
        help="synthesise the full design (30-40 minutes on 2 cores), even if a report is cached",
    )
    r.add_argument("--out", help="synthesis folder (default: the build cache)")
    r.set_defaults(func=cli_report)
    m = hs.add_parser("simulate", help="one frame through converter -> transform -> array (RTL)")
    m.add_argument(
        "input",
        help="capture (pcap, bag): the first BASES complete frames are the "
        "bases, the next one the query frame",
    )
    m.add_argument("--bases", type=int, default=2, help="base frames, 1..5 (default 2)")
    m.add_argument("--nnt-m", type=float, default=0.2, help="NNT in metres (0: brute force)")
    m.add_argument(
        "--nnt", dest="nnt_m", type=float, action=Renamed, new="--nnt-m", help=argparse.SUPPRESS
    )
    m.add_argument("--lookahead", type=int, default=50, help="rounds after the NNT hit (50)")
    m.add_argument("--rows", type=int, default=20, help="i: query entries (20)")
    m.add_argument("--lanes", type=int, default=10, help="k: data entries (10)")
    m.add_argument("--tum", help="poses (TUM) of the frames; default: identity (static sensor)")
    m.add_argument("--simulator", choices=["verilator", "iverilog", "none"], default="verilator")
    m.add_argument("--vectors", help="keep the vector files in this folder")
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.set_defaults(func=cli_simulate)
