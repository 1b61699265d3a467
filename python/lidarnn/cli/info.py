"""``lidarnn info``: what a capture or a point-cloud sequence holds."""

from __future__ import annotations

import argparse
import json

from ._common import EXIT_ERROR, EXIT_OK, INPUT_HELP
from .options import add_reader_options, check_decoded, reader_options, run_config


def cmd_info(a: argparse.Namespace) -> int:
    from ..io import info

    cfg = run_config(a)
    r = info(a.input, sensor=cfg.reader.sensor, **reader_options(a.input, cfg))
    check_decoded(a.input, cfg.reader, r["describe"], r["counters"], r.get("unknown_traffic"))
    if a.json:
        r.pop("counters")
        print(json.dumps(r, indent=2, sort_keys=True))
        return EXIT_OK
    from rich.table import Table

    t = Table(title=f"{a.input}", show_header=False)
    if r["sensor"] == "organized":  # a point-cloud sequence
        return _print_sequence_info(r, t)
    keys = [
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
    ]
    _print_rows(t, r, keys)
    return EXIT_OK


def _print_rows(t, r: dict, keys: list) -> None:
    """The table of ``keys`` of ``r`` and its warnings, on stdout."""
    from ._common import console

    for k in keys:
        t.add_row(k, str(r[k]))
    for k, v in sorted(r["warnings"].items()):
        t.add_row(f"warning: {k}", str(v))
    console().print(t)


def _print_sequence_info(r: dict, t) -> int:
    from ._common import console

    keys = [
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
    ]
    _print_rows(t, r, keys)
    err = console(stderr=True)
    for note in r["notes"]:
        err.print(f"note: {note}")
    for problem in r["problems"]:
        err.print(f"skipped: {problem}")
    from ..sequence import DROPPED_WARNING_FRACTION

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


def add_parser(sub) -> None:
    s = sub.add_parser(
        "info",
        help="summarise a capture: sensor, packets, frames, warnings",
        description="Read a capture and print what it holds.",
    )
    s.add_argument("input", help=INPUT_HELP)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    add_reader_options(s)
    s.set_defaults(func=cmd_info)
