"""The external tools (iverilog, Verilator, yosys), where the hardware sources and the build
cache live, and running a tool with a clear error."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Sequence


class HwError(RuntimeError):
    """A tool is missing or a simulation/synthesis failed."""


def hw_dir() -> Path:
    """hw/ (RTL, benches, synthesis scripts): $LIDARNN_HW_DIR, the installed copy, or the checkout."""
    env = os.environ.get("LIDARNN_HW_DIR")
    for p in ([Path(env)] if env else []) + [
        Path(__file__).parent,  # installed: the package folder also holds rtl/, tb/, synth/
        Path(__file__).resolve().parents[3] / "hw",  # the checkout: python/lidarnn/hw -> hw/
    ]:
        if (p / "rtl" / "nn_array.v").exists():
            return p
    raise HwError("hardware sources not found (set LIDARNN_HW_DIR to the repository's hw/)")


def work_dir() -> Path:
    """Where simulator builds are cached ($LIDARNN_HW_BUILD, default ~/.cache/lidarnn/hw)."""
    p = Path(os.environ.get("LIDARNN_HW_BUILD", Path.home() / ".cache" / "lidarnn" / "hw"))
    p.mkdir(parents=True, exist_ok=True)
    return p


def tool(name: str) -> str:
    """The path of an installed tool (HwError naming how to install it otherwise)."""
    path = shutil.which(name)
    if not path:
        raise HwError(
            f"{name} not found: install it (Debian 12: apt-get install verilator iverilog yosys)"
        )
    return path


def run_tool(cmd: Sequence[str], cwd: Path, timeout: float, what: str) -> str:
    """Runs cmd in cwd; its output, or HwError with the tail of its output."""
    try:
        r = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        raise HwError(f"{what}: timed out after {timeout:.0f} s") from e
    if r.returncode != 0:
        raise HwError(
            f"{what} failed (exit {r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        )
    return r.stdout + r.stderr


def yosys_datdir() -> str:
    tool("yosys")
    cfg = shutil.which("yosys-config")
    if cfg:
        return subprocess.run([cfg, "--datdir"], capture_output=True, text=True).stdout.strip()
    return "/usr/share/yosys"


def yosys_version() -> str:
    return subprocess.run([tool("yosys"), "-V"], capture_output=True, text=True).stdout.strip()
