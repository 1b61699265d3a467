"""``lidarnn decode``: every frame of a capture into files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import EXIT_OK, INPUT_HELP, progress
from .options import add_reader_options, check_decoded, reader_options, run_config


def cmd_decode(a: argparse.Namespace) -> int:
    from .. import formats
    from ..io import open as open_source

    cfg = run_config(a)
    stream = open_source(a.input, sensor=cfg.reader.sensor, **reader_options(a.input, cfg))
    out = Path(a.output)
    n = 0
    with progress() as prog:
        task = prog.add_task("decoding frames", total=None)
        if a.archive:
            frames = list(stream)
            check_decoded(a.input, cfg.reader, stream.describe(), stream.stats(), _unknown(stream))
            formats.write_archive(out, frames)
            n = len(frames)
        else:
            for f in stream:  # the folder is made for the first frame: none, no folder
                out.mkdir(parents=True, exist_ok=True)
                formats.write_frame(out / f"frame_{f.index:06d}.{a.format}", f, a.format)
                n += 1
                prog.update(task, advance=1)
    st = stream.stats()
    check_decoded(a.input, cfg.reader, stream.describe(), st, _unknown(stream))
    print(f"{n} frames, {st.get('points', 0)} points -> {out}", file=sys.stderr)
    return EXIT_OK


def _unknown(stream) -> dict:
    """What a packet stream could not decode (ports, sizes); {} for other sources."""
    return stream.unknown_traffic() if hasattr(stream, "unknown_traffic") else {}


def add_parser(sub) -> None:
    s = sub.add_parser(
        "decode",
        help="decode a capture into point-cloud files",
        description="Decode every frame of a capture into files.",
    )
    s.add_argument("input", help=INPUT_HELP)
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
    add_reader_options(s)
    s.set_defaults(func=cmd_decode)
