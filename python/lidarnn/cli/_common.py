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


class Progress:
    """A long run's progress on stderr. On a terminal: a rich bar with the count, the share of
    the input read and the time left (where the source knows its size: files, folders);
    otherwise (a log, CI) a line every ``every_s`` seconds, and none for a run shorter than that.
    ``fraction``: a callable giving the share of the input read (0-1) or None."""

    def __init__(
        self, label: str, unit: str = "frames", fraction=None, every_s: float = 5.0, rate=True
    ):
        self.label, self.unit, self.every_s, self.rate = label, unit, every_s, rate
        self.fraction = fraction or (lambda: None)
        self.count = 0
        self._bar = None
        self._t0 = self._last = 0.0

    def __enter__(self) -> "Progress":
        import time

        self._t0 = self._last = time.monotonic()
        if sys.stderr.isatty():
            from rich.progress import (
                BarColumn,
                TaskProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as Bar

            self._bar = Bar(
                TextColumn("{task.description}"),
                BarColumn(),
                TaskProgressColumn(),
                TextColumn("{task.fields[count]} " + self.unit),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                transient=True,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=None, count=0)
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def advance(self, n: int = 1) -> None:
        import time

        self.count += n
        f = self.fraction()
        if self._bar is not None:
            done = {} if f is None else {"total": 1000, "completed": round(1000 * f)}
            self._bar.update(self._task, count=self.count, **done)
            return
        now = time.monotonic()
        if now - self._last < self.every_s:
            return
        self._last = now
        elapsed = now - self._t0
        line = f"{self.label}: {self.count} {self.unit}"
        if self.rate:
            line += f", {self.count / elapsed:.1f} {self.unit}/s"
        if f is not None and 0 < f < 1:
            line += f", {f:.0%} done, about {elapsed * (1 - f) / f:.0f} s left"
        elif f is not None and f >= 1:
            line += f", done in {elapsed:.0f} s"
        print(line, file=sys.stderr, flush=True)
