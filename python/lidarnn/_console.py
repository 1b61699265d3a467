"""Console output that reads well on a terminal and stays whole when piped."""

from __future__ import annotations

import sys


def console(stderr: bool = False):
    """A rich Console for stdout (or stderr): styled on a terminal; piped or redirected, plain
    text that is never wrapped or truncated (rich would fit tables and lines to 80 columns)."""
    from rich.console import Console

    if (sys.stderr if stderr else sys.stdout).isatty():
        return Console(stderr=stderr)
    return Console(stderr=stderr, width=100_000, soft_wrap=True, no_color=True, highlight=False)
