"""``lidarnn decode``: the frames of a capture into files.

What ``-o`` names decides what is written: a single-file format (``.pcd``, ``.ply``, ``.bin``)
takes one frame (the first complete one, or ``--frame N``); a container takes every frame:
``.npz`` (or ``--archive``), ``.mcap`` (sensor_msgs/msg/PointCloud2, one organized cloud a frame,
as the ROS drivers publish them: Foxglove, RViz via ``ros2 bag play``, and lidarnn open it),
or a folder with ``--format rosbag2`` (the same messages in a sqlite3 ROS 2 bag); any other
name is a folder with a file per frame in ``--format``. Partial revolutions (a capture's first and last sweeps) are skipped, as
``lidarnn odometry`` skips them, unless ``--include-incomplete``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import EXIT_OK, INPUT_HELP, Progress, UsageError
from .options import add_option_flags, add_reader_options, check_decoded, reader_options, run_config

SINGLE_FILE = (".pcd", ".ply", ".bin")  # one frame a file


def output_kind(out: Path, archive: bool, fmt: str) -> str:
    """'file', 'archive', 'mcap', 'rosbag2' or 'folder': what -o names (the module's doc)."""
    suffix = out.suffix.lower()
    if archive or suffix == ".npz":
        if suffix not in ("", ".npz"):
            raise UsageError(f"--archive writes one .npz file, not {out}")
        return "archive"
    if suffix == ".mcap":
        return "mcap"
    if fmt == "rosbag2":
        if suffix in SINGLE_FILE:
            raise UsageError(f"--format rosbag2 writes a bag folder, not the file {out}")
        return "rosbag2"
    return "file" if suffix in SINGLE_FILE else "folder"


def _suffix(out: Path, a: argparse.Namespace) -> str:
    """The per-frame file format: the file's suffix, or --format for a folder."""
    return out.suffix.lstrip(".").lower() if out.suffix.lower() in SINGLE_FILE else a.format


def cmd_decode(a: argparse.Namespace) -> int:
    from ..io import open as open_source

    cfg = run_config(a)
    if a.output is None and not (a.view or a.rerun):
        raise UsageError("-o/--output is needed (or --view / --rerun FILE to only look)")
    out = Path(a.output) if a.output is not None else None
    kind = output_kind(out, a.archive, a.format) if out is not None else "none"
    if a.organized and (kind not in ("file", "folder") or _suffix(out, a) != "pcd"):
        raise UsageError("--organized writes PCD files (-o x.pcd, or a folder with --format pcd)")
    if a.frame is not None and kind != "file":
        raise UsageError(
            f"--frame picks the frame of a single-file output ({', '.join(SINGLE_FILE)})"
        )
    stream = open_source(a.input, sensor=cfg.reader.sensor, **reader_options(a.input, cfg))
    keep_partial = cfg.odometry.include_incomplete
    seen = {"frames": 0, "partial": []}  # partial: the indices of those skipped

    def frames():
        for f in stream:
            seen["frames"] += 1
            if not f.complete and not keep_partial:
                seen["partial"].append(f.index)
                continue
            yield f

    with Progress("decoding frames", fraction=getattr(stream, "progress", None)) as prog:
        written = _write(kind, out, _viewed(frames(), a), a, prog.advance)
    st = stream.stats()
    unknown = stream.unknown_traffic() if hasattr(stream, "unknown_traffic") else {}
    check_decoded(a.input, cfg.reader, stream.describe(), st, unknown)
    return _report(kind, out, written, seen, a)


def _viewed(frames, a: argparse.Namespace):
    """The frames, each shown in the Rerun viewer (--view) or recorded (--rerun) on its way."""
    if not (a.view or a.rerun):
        yield from frames
        return
    from ..viewer import View

    with View(f"decode {Path(a.input).name}", path=a.rerun, spawn=a.view) as view:
        for f in frames:
            view.frame(f)
            yield f


def _write(kind: str, out: Path, frames, a: argparse.Namespace, tick) -> list:
    """Writes the frames as `kind` says; the frames written (their index and points)."""
    from .. import formats

    written = []
    if kind == "none":  # only viewed
        for f in frames:
            written.append((f.index, f.num_valid))
            tick()
        return written
    if kind == "archive":
        kept = list(frames)
        if kept:
            formats.write_archive(out, kept)
        return [(f.index, f.num_valid) for f in kept]
    if kind in ("mcap", "rosbag2"):
        from ..pointcloud2 import write_frames

        def counted():
            for f in frames:
                written.append((f.index, f.num_valid))
                tick()
                yield f

        write_frames(out, counted(), "sqlite3", a.topic_out, a.frame_id)
        return written
    for f in frames:
        if kind == "file":
            if a.frame is not None and f.index != a.frame:
                continue
            formats.write_frame(out, f, out.suffix.lstrip(".").lower(), a.organized)
            return [(f.index, f.num_valid)]
        out.mkdir(parents=True, exist_ok=True)  # made for the first frame: none, no folder
        formats.write_frame(out / f"frame_{f.index:06d}.{a.format}", f, a.format, a.organized)
        written.append((f.index, f.num_valid))
        tick()
    return written


def _report(kind: str, out: Path, written: list, seen: dict, a: argparse.Namespace) -> int:
    from .. import Error

    n = len(seen["partial"])
    partial = (
        f" ({n} partial revolution{'s' if n > 1 else ''} skipped; --include-incomplete keeps "
        f"{'them' if n > 1 else 'it'})"
        if n
        else ""
    )
    if not written:
        if a.frame is not None and a.frame in seen["partial"]:
            raise Error(f"{a.input}: frame {a.frame} is a partial revolution{partial}")
        if a.frame is not None:
            raise Error(f"{a.input}: no frame {a.frame}: {seen['frames']} frames decoded")
        raise Error(f"{a.input}: no complete frame to write: {seen['frames']} decoded{partial}")
    points = sum(k for _, k in written)
    shown = " and ".join(
        x for x in ("the viewer" if a.view else "", str(a.rerun) if a.rerun else "") if x
    )
    dest = " and ".join(str(x) for x in (out, shown) if x)
    if kind == "file":  # the stream was read up to that frame only
        print(f"frame {written[0][0]}, {points} points -> {dest}", file=sys.stderr)
    else:
        print(f"{len(written)} frames, {points} points -> {dest}{partial}", file=sys.stderr)
    return EXIT_OK


def add_parser(sub) -> None:
    s = sub.add_parser(
        "decode",
        help="decode a capture into point-cloud files",
        description=__doc__.split("\n\n", 1)[1].replace("``", "'"),
    )
    s.add_argument("input", help=INPUT_HELP)
    s.add_argument(
        "-o",
        "--output",
        help="a .pcd / .ply / .bin file (one frame); a .npz or .mcap file (every frame); or a "
        "folder (one file per frame in --format, or a ROS 2 bag with --format rosbag2)",
    )
    s.add_argument(
        "--format",
        choices=["pcd", "ply", "bin", "npz", "rosbag2"],
        default="pcd",
        help="file format per frame in a folder (pcd: binary PCD; bin: KITTI; npz: whole grids), "
        "or rosbag2: the folder is a ROS 2 bag (sqlite3) of PointCloud2",
    )
    s.add_argument(
        "--organized",
        action="store_true",
        help="PCD: every cell, WIDTH = columns and HEIGHT = rings, NaN where no return",
    )
    s.add_argument(
        "--frame-id",
        default="lidar",
        help="PointCloud2 outputs (.mcap, rosbag2): the header's frame_id (default lidar)",
    )
    s.add_argument(
        "--topic-out",
        default="/points",
        help="PointCloud2 outputs: the topic (default /points)",
    )
    s.add_argument(
        "--frame",
        type=int,
        metavar="N",
        help="the frame to write into a single-file output (its index; default the first complete)",
    )
    s.add_argument(
        "--archive", action="store_true", help="write every frame into one .npz file (as -o x.npz)"
    )
    s.add_argument("--view", action="store_true", help="show the frames in the Rerun viewer")
    s.add_argument("--rerun", metavar="RRD", help="record the frames for the Rerun viewer (.rrd)")
    add_option_flags(s, "odometry", only={"include_incomplete"})
    add_reader_options(s)
    s.set_defaults(func=cmd_decode)
