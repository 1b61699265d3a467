"""Logic depth per register bank, from a yosys JSON netlist: an estimate from the netlist's
structure, not a timing analysis."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from .design import RTL
from .synthesis import default_tables
from .tools import hw_dir, run_tool, tool

_SEQ = {"FDRE", "FDSE", "FDCE", "FDPE", "RAMB36E1", "RAMB18E1", "SRL16E", "SRLC32E"}
_LUTS = {
    "LUT1",
    "LUT2",
    "LUT3",
    "LUT4",
    "LUT5",
    "LUT6",
    "RAM32M",
    "RAM64M",
    "RAM32X1D",
    "RAM64X1D",
    "RAM128X1D",
}  # LUT RAM reads are asynchronous: one LUT level


def _dsp_registered(cell: dict) -> bool:
    p = cell.get("parameters", {})
    return any(
        int(str(p.get(k, "0")), 2 if set(str(p.get(k, "0"))) <= {"0", "1"} else 10) != 0
        for k in ("MREG", "PREG")
    )


def _is_sequential(cell: dict) -> bool:
    return cell["type"] in _SEQ or (cell["type"] == "DSP48E1" and _dsp_registered(cell))


def _top_module(netlist: dict) -> dict:
    """The netlist's top module (its only one, the one marked top, or the first)."""
    ((_, mod),) = [
        (k, v)
        for k, v in netlist["modules"].items()
        if v.get("attributes", {}).get("top") or len(netlist["modules"]) == 1
    ] or [next(iter(netlist["modules"].items()))]
    return mod


def _bit_names(mod: dict) -> dict:
    """Bit -> the user-visible wire names on it (a register's bits also carry the names of wires
    aliasing them)."""
    bitnames: dict = {}
    for n, nn in mod["netnames"].items():
        if n.startswith("$"):
            continue
        for b in nn["bits"]:
            if isinstance(b, int):
                bitnames.setdefault(b, []).append(n)
    return bitnames


def _drivers(cells: dict) -> dict:
    """Bit -> (cell, output port) driving it."""
    driver = {}
    for cn, c in cells.items():
        for port, bits in c["connections"].items():
            if c.get("port_directions", {}).get(port) == "output":
                for b in bits:
                    if isinstance(b, int):
                        driver[b] = (cn, port)
    return driver


class _Arrival:
    """(lut levels, carry chains, carry4 cells, dsps) of the deepest combinational path ending at
    a bit, memoised per cell (per output port for a CARRY4)."""

    def __init__(self, cells: dict, driver: dict):
        self.cells, self.driver, self.memo = cells, driver, {}

    def __call__(self, bit):
        cells, driver, memo = self.cells, self.driver, self.memo
        if not isinstance(bit, int) or bit not in driver:
            return (0, 0, 0, 0)
        cn, port = driver[bit]
        key = (cn, port if cells[cn]["type"] == "CARRY4" else "")
        if key in memo:
            return memo[key]
        c = cells[cn]
        if _is_sequential(c):
            memo[key] = (0, 0, 0, 0)
            return memo[key]
        memo[key] = (0, 0, 0, 0)  # cycle guard (combinational loops do not exist here)
        best = [0, 0, 0, 0]
        for p, bits in c["connections"].items():
            if c.get("port_directions", {}).get(p) != "input":
                continue
            for b in bits:
                a = self(b)
                if (
                    c["type"] == "CARRY4"
                    and p == "CI"
                    and isinstance(b, int)
                    and b in driver
                    and cells[driver[b][0]]["type"] == "CARRY4"
                ):
                    a = (a[0], a[1] - 1, a[2], a[3])  # the same chain goes on
                best = [max(x, y) for x, y in zip(best, a)]
        t = c["type"]
        if t in _LUTS:
            best[0] += 1
        elif t == "CARRY4":
            best[1] += 1
            best[2] += 1
        elif t == "DSP48E1":
            best[3] += 1
        memo[key] = tuple(best)
        return memo[key]


def stage_depths(netlist_json: Path, bank_of) -> list[dict]:
    """Per register bank (bank_of(reg name) -> label or None), the deepest logic feeding it:
    LUT levels, carry chains in series (a CARRY4 fed by another CARRY4's carry continues its
    chain), CARRY4 cells in series, DSP48E1 without output registers. An estimate from the
    netlist's structure, not a timing analysis (no CARRY4 timing arcs in yosys' sta)."""
    mod = _top_module(json.loads(Path(netlist_json).read_text()))
    cells = mod["cells"]
    bitnames = _bit_names(mod)
    sys.setrecursionlimit(100000)  # the arrival walk recurses along the deepest path
    arrival = _Arrival(cells, _drivers(cells))
    banks: dict = {}
    for cn, c in cells.items():
        if not _is_sequential(c) or not c["type"].startswith("FD"):
            continue
        q = c["connections"].get("Q", [None])[0]
        label = next((x for x in map(bank_of, bitnames.get(q, [])) if x), None)
        if label is None:
            continue
        a = (0, 0, 0, 0)
        for p in ("D", "CE", "R", "S", "CLR", "PRE"):
            for b in c["connections"].get(p, []):
                a = tuple(max(x, y) for x, y in zip(a, arrival(b)))
        cur = banks.get(label, (0, 0, 0, 0))
        banks[label] = tuple(max(x, y) for x, y in zip(cur, a))
    return [
        {"bank": k, "lut_levels": v[0], "carry_chains": v[1], "carry4_cells": v[2], "dsp": v[3]}
        for k, v in banks.items()
    ]


_ROW_BANKS = [
    ("a_", "row A issue"),
    ("s1_", "row S1 diff"),
    ("s2_", "row S2 square"),
    ("s3_", "row S3 add"),
    ("s4_", "row S4 add"),
    ("s5_", "row S5 hit"),
    ("s6_", "row S6 delay"),
    ("s7_", "row S7 mask/key"),
    ("t1_", "row T1 min"),
    ("t2_", "row T2 min"),
    ("t3_", "row T3 min"),
    ("t4_", "row T4 min"),
    ("best", "row best"),
    ("comps", "row computations"),
    ("end_round", "row end_round"),
    ("hit", "row hit"),
    ("t0", "row t0"),
    ("j", "row walk pointers"),
    ("state", "row state"),
]


def _base_name(n: str) -> str:
    n = n.lstrip("\\")
    return n.split(".")[-1]


def _row_bank(n: str):
    b = _base_name(n)
    for pre, label in _ROW_BANKS:
        if (
            b == pre
            or b.startswith(pre)
            and (pre.endswith("_") or b[len(pre) : len(pre) + 1] in ("", "["))
        ):
            return label
    return None


def _suffix_bank(prefix: str, last: int):
    def f(n: str):
        b = _base_name(n).split("[")[0]
        if b.startswith("out_"):
            return f"{prefix}{last}"
        m = re.search(r"(\d)$", b)
        return f"{prefix}{m.group(1)}" if m and b not in ("rx_q", "rz_q") else None

    return f


def _array_bank(n: str):
    b = _base_name(n).split("[")[0]
    if b.startswith("d1_"):
        return "array dispatch"
    if b.startswith("cfg_"):
        return "array config"
    if "rd_ptr" in b or "wr_ptr" in b or "count" in b:
        return "array FIFOs"
    return None


DEPTH_UNITS = [  # (top, parameters, bank labeller, files)
    ("nn_row", {"LANES": 10, "BASES": 5, "AB": 16, "BW": 3}, _row_bank, ["rtl/nn_row.v"]),
    ("nn_array", {"ROWS": 20, "LANES": 1, "BASES": 1, "AB": 16}, _array_bank, RTL),
    ("coord_convert", {}, _suffix_bank("conv C", 6), ["rtl/coord_convert.v"]),
    ("pose_transform", {}, _suffix_bank("xf X", 4), ["rtl/pose_transform.v"]),
]


def depth_report(out: Path) -> list[dict]:
    """Synthesise each unit alone (the full row; the controller at 20 rows) and read the depth
    of the logic feeding every register bank."""
    hw = hw_dir()
    out.mkdir(parents=True, exist_ok=True)
    default_tables(out)
    rows = []
    for top, prm, bank_of, files in DEPTH_UNITS:
        ch = " ".join(f"-set {k} {v}" for k, v in prm.items())
        script = [
            f"read_verilog -defer {' '.join(str(hw / f) for f in files)}",
            f"chparam {ch} {top}" if ch else "",
            f"hierarchy -check -top {top}",
            "synth_xilinx -family xc7 -noiopad -flatten",
            f"write_json {top}.json",
        ]
        (out / f"{top}.ys").write_text("\n".join(s for s in script if s) + "\n")
        run_tool([tool("yosys"), "-q", "-l", f"{top}.log", f"{top}.ys"], out, 1800, f"yosys {top}")
        rows += stage_depths(out / f"{top}.json", bank_of)
    return rows
