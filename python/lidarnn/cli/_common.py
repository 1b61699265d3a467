"""What the subcommands share: exit codes, the input's help, argparse types, the progress bar."""

from __future__ import annotations

import argparse
import sys

from .._console import console  # noqa: F401 - the subcommands' console

# 0 success, 1 a bug in lidarnn (a traceback), 2 an error the user can act on (one line),
# 64 bad usage (sysexits' EX_USAGE), 130 interrupted (128 + SIGINT, as shells report it)
EXIT_OK, EXIT_BUG, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 64, 130


class UsageError(Exception):
    """Arguments argparse cannot check alone (one needs another): bad usage, exit EXIT_USAGE."""


class Parser(argparse.ArgumentParser):
    """argparse with bad usage exiting EXIT_USAGE (argparse's own is 2, which here means an
    error in the input); the subcommands' parsers are of this class too."""

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


INPUT_HELP = (
    "pcap/pcapng file, ROS 2 bag (.db3/.mcap or its folder) of packets or "
    "PointCloud2, raw payload file, udp://HOST:PORT (live), or a point-cloud "
    "sequence: a folder or glob of KITTI .bin / PCD / PLY / .npy scans"
)


def positive(kind):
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


def progress():
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}"),
        TimeElapsedColumn(),
        transient=True,
        disable=not sys.stderr.isatty(),
    )
