"""yosys synth_xilinx of the design and its resource table against the XC7K325T."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Optional

import numpy as np

from .. import _core
from .design import FRONT, FULL, RTL
from .tools import hw_dir, run_tool, tool, work_dir, yosys_version

# XC7K325T capacity (7 Series FPGAs Data Sheet DS180): LUTs, flip-flops, DSP48E1, BRAM36
DEVICE = {
    "name": "XC7K325T",
    "lut": 203800,
    "ff": 407600,
    "dsp": 840,
    "bram": 445,
    "carry4": 203800 // 4,
}
# the RTL modules' names of the design parameters (yosys chparam)
_RTL_PARAM = {
    "rows": "ROWS",
    "lanes": "LANES",
    "bases": "BASES",
    "addr_bits": "AB",
    "qfifo_depth": "QFIFO_DEPTH",
    "rfifo_depth": "RFIFO_DEPTH",
}


def default_tables(out: Path) -> None:
    """The converter ROM files of the RS-16's factory vertical angles (synthesis needs ROM
    contents; the calibration does not change the resources)."""
    z = np.zeros((16, 1), dtype=np.uint16)
    cal = {"vertical_deg": [float(v) for v in range(-15, 16, 2)], "distance_resolution_m": 0.005}
    f = _core.HwFrame(z, z, z.astype(np.uint8), np.arange(16, dtype=np.uint8), cal, np.eye(4))
    f.write_convert_vectors(str(out))


def synthesize(
    prm: Optional[dict] = None,
    top: str = "lidarnn_top",
    out: Optional[Path] = None,
    netlist: bool = False,
    timeout: float = 3600,
) -> dict:
    """yosys synth_xilinx -family xc7 of the design; returns the resource table (and writes
    report.json, stat.txt, and with netlist=True netlist.v into out)."""
    prm = dict(prm or FULL)
    hw = hw_dir()
    out = Path(out or work_dir() / f"synth-{top}-{'-'.join(str(prm[k]) for k in sorted(prm))}")
    out.mkdir(parents=True, exist_ok=True)
    files = RTL + (FRONT if top == "lidarnn_top" else [])
    if top == "lidarnn_top":
        default_tables(out)
    chparams = " ".join(f"-set {_RTL_PARAM[k]} {v}" for k, v in prm.items() if k in _RTL_PARAM)
    script = (
        (hw / "synth" / "synth_xc7.ys")
        .read_text()
        .format(
            files=" ".join(str(hw / f) for f in files),
            chparam=f"chparam {chparams} {top}" if chparams else "",
            top=top,
            extra="write_verilog -noattr netlist.v" if netlist else "",
        )
    )
    (out / "synth.ys").write_text(script)
    t0 = time.perf_counter()
    run_tool([tool("yosys"), "-q", "-l", "yosys.log", "synth.ys"], out, timeout, f"yosys {top}")
    seconds = time.perf_counter() - t0
    rep = parse_stat((out / "stat.txt").read_text())
    rep.update(top=top, params=prm, seconds=round(seconds, 1), yosys=yosys_version())
    (out / "report.json").write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    return rep


# LUT-equivalents of the LUT-based primitives (each is built from 6-input LUTs in a SLICEM)
# INV: yosys leaves inverters as cells; counted as LUT1s (the vendor flow folds most into LUTs)
_LUT_CELLS = {
    "INV": 1,
    "LUT1": 1,
    "LUT2": 1,
    "LUT3": 1,
    "LUT4": 1,
    "LUT5": 1,
    "LUT6": 1,
    "LUT6_2": 1,
    "SRL16E": 1,
    "SRLC32E": 1,
    "RAM32X1D": 2,
    "RAM64X1D": 2,
    "RAM128X1D": 4,
    "RAM32M": 4,
    "RAM64M": 4,
    "RAM32X1S": 1,
    "RAM64X1S": 1,
    "RAM128X1S": 2,
    "RAM256X1S": 4,
}
_FF_CELLS = {"FDRE", "FDSE", "FDCE", "FDPE"}


def parse_stat(text: str) -> dict:
    """Resource table from yosys `stat` of a flattened synth_xilinx netlist."""
    cells = {}
    for m in re.finditer(r"^\s+(\$?[A-Za-z0-9_]+)\s+(\d+)\s*$", text, re.M):
        cells[m.group(1)] = cells.get(m.group(1), 0) + int(m.group(2))
    lut = sum(n * _LUT_CELLS[c] for c, n in cells.items() if c in _LUT_CELLS)
    ff = sum(n for c, n in cells.items() if c in _FF_CELLS)
    dsp = cells.get("DSP48E1", 0)
    bram = cells.get("RAMB36E1", 0) + cells.get("RAMB18E1", 0) / 2
    carry4 = cells.get("CARRY4", 0)
    rep = {
        "lut": lut,
        "ff": ff,
        "dsp": dsp,
        "bram": bram,
        "carry4": carry4,
        "lutram": sum(
            n * _LUT_CELLS[c] for c, n in cells.items() if c.startswith("RAM") and c in _LUT_CELLS
        ),
        "srl": sum(n for c, n in cells.items() if c.startswith("SRL")),
        "cells": cells,
        "device": DEVICE["name"],
    }
    rep["utilisation"] = {k: rep[k] / DEVICE[k] for k in ("lut", "ff", "dsp", "bram", "carry4")}
    rep["fits"] = all(rep[k] <= DEVICE[k] for k in ("lut", "ff", "dsp", "bram", "carry4"))
    return rep


def format_report(rep: dict) -> str:
    rows = [
        ("LUT", "lut"),
        ("FF", "ff"),
        ("DSP48E1", "dsp"),
        ("BRAM36", "bram"),
        ("CARRY4", "carry4"),
    ]
    lines = [
        f"yosys synth_xilinx -family xc7, top {rep['top']}, "
        f"{rep['params']['rows']} x {rep['params']['lanes']} array, {rep['params']['bases']} bases",
        f"{'resource':<10}{'used':>10}{DEVICE['name']:>12}{'use':>8}",
    ]
    for name, k in rows:
        v = rep[k]
        lines.append(f"{name:<10}{v:>10g}{DEVICE[k]:>12}{100 * v / DEVICE[k]:>7.1f}%")
    lines.append(f"fits: {'yes' if rep['fits'] else 'NO'}")
    stages = rep.get("stages")
    if stages:
        lines.append(
            "logic depth per register bank (estimate from the netlist: LUT levels, carry "
            "chains and CARRY4 cells in series; not a timing analysis)"
        )
        for s in stages:
            lines.append(
                f"  {s['bank']:<16} luts {s['lut_levels']:>2}  chains {s['carry_chains']}  "
                f"carry4 {s['carry4_cells']:>2}  dsp {s['dsp']}"
            )
    lines.append("No timing closure or power is claimed: that needs the vendor tools and a board.")
    return "\n".join(lines)
