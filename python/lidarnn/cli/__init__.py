"""The ``lidarnn`` command line: one entry point, one subcommand per task, each in its own module
(info, decode, simulate, odometry, batch, bench; hw in lidarnn.hw)."""

from __future__ import annotations

import argparse
import sys
import traceback
from typing import Sequence

from . import batch, bench, decode, info, odometry, simulate
from ._common import (
    EXIT_BUG,
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    Parser,
    UsageError,
)
from .odometry import MAX_FLAGGED_FRACTION
from .options import CONFIG_ONLY, RENAMED_FLAGS, flag_of, run_config

__all__ = [
    "CONFIG_ONLY",
    "EXIT_BUG",
    "EXIT_ERROR",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_USAGE",
    "MAX_FLAGGED_FRACTION",
    "RENAMED_FLAGS",
    "build_parser",
    "flag_of",
    "main",
    "run_config",
]


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__, _core

    p = Parser(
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
    for command in (info, decode, simulate, odometry, batch, bench):
        command.add_parser(sub)
    from .. import hw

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
    """Runs one subcommand. Bad usage (an unknown flag, a bad value, a missing argument) exits 64
    with argparse's usage line; a user error (lidarnn.Error, a ValueError from bad input, an
    OSError of a file, a hardware tool's HwError) is one line on stderr and exit 2; Ctrl-C exits
    130; anything else is a bug: its traceback, a line asking to report it, exit 1."""
    p = build_parser()
    a = p.parse_args(argv)
    from .. import Error, __version__
    from ..hw import HwError  # a tool missing, failing or timing out: not lidarnn's bug

    try:
        return a.func(a)
    except UsageError as e:
        print(f"lidarnn {a.command}: usage error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"lidarnn {a.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (Error, ValueError, OSError, HwError) as e:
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
