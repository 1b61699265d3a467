"""What every benchmark's results carry: the machine they were measured on, and the JSON file."""

from __future__ import annotations

import os

from .. import _core


def write_json(doc, path=None) -> None:
    """A benchmark's results: printed, and written to ``path`` (bench/results/*.json) if given."""
    import json
    from pathlib import Path

    text = json.dumps(doc, indent=2)
    if path:
        Path(path).write_text(text + "\n")
    print(text)


def machine() -> dict:
    """What the numbers depend on: CPU, cores, compiler and flags, commit."""
    import platform
    import subprocess

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=os.path.dirname(__file__),
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    compiler, flags = _core.build_info
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "compiler": compiler,
        "flags": flags.strip(),
        "commit": commit or None,
        "lidarnn": _core.__version__,
    }
