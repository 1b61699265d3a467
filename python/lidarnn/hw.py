"""The hardware twin (issue D): build and run the RTL test benches, compare them with the C++
integer model, synthesise with yosys and report resources against the XC7K325T.

The C++ model (``cpp/lidarnn/hw``) is the single source of truth: it writes every test bench's
input files and the results it expects; the benches write what the RTL produced; both are
compared line for line (ids, squared distances, counts and cycles).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from . import _core

CLOCK_HZ = 200e6  # the paper's clock; latencies are cycles / CLOCK_HZ, not a timing claim

# XC7K325T capacity (7 Series FPGAs Data Sheet DS180): LUTs, flip-flops, DSP48E1, BRAM36
DEVICE = {
    "name": "XC7K325T",
    "lut": 203800,
    "ff": 407600,
    "dsp": 840,
    "bram": 445,
    "carry4": 203800 // 4,
}

RTL = ["rtl/nn_fifo.v", "rtl/nn_row.v", "rtl/nn_array.v"]
FRONT = ["rtl/coord_convert.v", "rtl/pose_transform.v", "rtl/lidarnn_top.v"]
BENCHES = {
    "array": (RTL + ["tb/common/tb_memory.v", "tb/array/tb_array.v"], "tb_array"),
    "top": (RTL + FRONT + ["tb/common/tb_memory.v", "tb/top/tb_top.v"], "tb_top"),
    "convert": (["rtl/coord_convert.v", "tb/convert/tb_convert.v"], "tb_convert"),
    "transform": (["rtl/pose_transform.v", "tb/transform/tb_transform.v"], "tb_transform"),
}
FULL = {"rows": 20, "lanes": 10, "bases": 5, "addr_bits": 16, "qfifo_depth": 8, "rfifo_depth": 8}
_VPARAM = {
    "rows": "ROWS",
    "lanes": "LANES",
    "bases": "BASES",
    "addr_bits": "AB",
    "qfifo_depth": "QFD",
    "rfifo_depth": "RFD",
}
_RTL_PARAM = {
    "rows": "ROWS",
    "lanes": "LANES",
    "bases": "BASES",
    "addr_bits": "AB",
    "qfifo_depth": "QFIFO_DEPTH",
    "rfifo_depth": "RFIFO_DEPTH",
}


class HwError(RuntimeError):
    """A tool is missing or a simulation/synthesis failed."""


def hw_dir() -> Path:
    """hw/ (RTL, benches, synthesis scripts): $LIDARNN_HW_DIR, the installed copy, or the checkout."""
    env = os.environ.get("LIDARNN_HW_DIR")
    for p in ([Path(env)] if env else []) + [
        Path(__file__).parent / "hw",
        Path(__file__).resolve().parents[2] / "hw",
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
    path = shutil.which(name)
    if not path:
        raise HwError(
            f"{name} not found: install it (Debian 12: apt-get install verilator iverilog yosys)"
        )
    return path


def _run(cmd: Sequence[str], cwd: Path, timeout: float, what: str) -> str:
    try:
        r = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        raise HwError(f"{what}: timed out after {timeout:.0f} s") from e
    if r.returncode != 0:
        raise HwError(
            f"{what} failed (exit {r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        )
    return r.stdout + r.stderr


def params(**overrides) -> dict:
    p = dict(FULL)
    p.update(overrides)
    return p


def build_bench(
    bench: str, prm: dict, simulator: str = "iverilog", netlist: Optional[Path] = None
) -> list[str]:
    """Compile a bench once per (bench, parameters, simulator, sources); returns the command
    that runs it (in a directory holding its vector files)."""
    files, top = BENCHES[bench]
    hw = hw_dir()
    srcs = [hw / f for f in files]
    defines = []
    if netlist is not None:  # gate level: the netlist replaces the RTL of the design under test
        srcs = [Path(netlist), Path(yosys_datdir()) / "xilinx" / "cells_sim.v"] + [
            hw / f for f in files if f.startswith("tb/")
        ]
        defines = ["GATE"]
    h = hashlib.sha1()
    for s in srcs:
        h.update(s.read_bytes())
    h.update(json.dumps([bench, prm, simulator, defines], sort_keys=True).encode())
    out = work_dir() / f"{bench}-{simulator}-{h.hexdigest()[:12]}"
    gparams = (
        {_VPARAM[k]: v for k, v in prm.items() if k in _VPARAM} if bench in ("array", "top") else {}
    )
    if simulator == "iverilog":
        exe = out / "sim.vvp"
        if not exe.exists():
            out.mkdir(parents=True, exist_ok=True)
            cmd = [tool("iverilog"), "-g2005", "-o", str(exe), "-s", top]
            cmd += [f"-P{top}.{k}={v}" for k, v in gparams.items()]
            cmd += [f"-D{d}" for d in defines] + [str(s) for s in srcs]
            _run(cmd, out, 600, f"iverilog {bench}")
        return [tool("vvp"), "-n", str(exe)]
    if simulator == "verilator":
        exe = out / f"V{top}"
        if not exe.exists():
            out.mkdir(parents=True, exist_ok=True)
            cmd = [
                tool("verilator"),
                "--binary",
                "--timing",
                "-O3",
                "-Wno-fatal",
                "-Wno-lint",
                "-Wno-style",
                "-Wno-TIMESCALEMOD",
                "-j",
                "2",
                "--top-module",
                top,
                "-Mdir",
                str(out),
                "-CFLAGS",
                "-O1",
            ]
            cmd += [f"-G{k}={v}" for k, v in gparams.items()]
            cmd += [f"-D{d}" for d in defines] + [str(s) for s in srcs]
            _run(cmd, out, 1200, f"verilator {bench}")
        return [str(exe)]
    raise HwError(f"unknown simulator {simulator!r} (iverilog or verilator)")


def run_bench(
    bench: str,
    vec_dir: Path,
    prm: dict,
    simulator: str = "iverilog",
    netlist: Optional[Path] = None,
    timeout: float = 600,
) -> dict:
    """Run a bench on the vectors in vec_dir; returns {"lines", "seconds", "log"}."""
    cmd = build_bench(bench, prm, simulator, netlist)
    got = Path(vec_dir) / "got.txt"
    got.unlink(missing_ok=True)
    t0 = time.perf_counter()
    log = _run(cmd, Path(vec_dir), timeout, f"{simulator} {bench} simulation")
    dt = time.perf_counter() - t0
    if "TIMEOUT" in log or not got.exists():
        raise HwError(f"{bench} bench did not finish:\n{log[-2000:]}")
    return {"lines": got.read_text().splitlines(), "seconds": dt, "log": log}


def compare_lines(got: list[str], expect: list[str]) -> dict:
    """Line-for-line agreement; the first difference is reported."""
    n = max(len(got), len(expect))
    bad = [i for i in range(n) if i >= len(got) or i >= len(expect) or got[i] != expect[i]]
    first = None
    if bad:
        i = bad[0]
        first = {
            "line": i,
            "rtl": got[i] if i < len(got) else None,
            "model": expect[i] if i < len(expect) else None,
        }
    return {"lines": n, "equal": n - len(bad), "differ": len(bad), "first": first}


# ---- frames as the hardware sees them -------------------------------------------------------


def hw_frame(frame, pose=None) -> "_core.HwFrame":
    """A decoded Frame (with its raw grid and calibration) and its pose (4 x 4, default I)."""
    if frame.raw_distance is None or frame.azimuth_cdeg is None or frame.calibration is None:
        raise ValueError("hw: the frame has no raw grid (decode it from a capture)")
    T = np.eye(4) if pose is None else np.ascontiguousarray(pose, dtype=np.float64)
    return _core.HwFrame(
        np.ascontiguousarray(frame.raw_distance, dtype=np.uint16),
        np.ascontiguousarray(frame.azimuth_cdeg, dtype=np.uint16),
        np.ascontiguousarray(frame.valid, dtype=np.uint8),
        np.ascontiguousarray(frame.channel_of_ring, dtype=np.uint8),
        dict(frame.calibration),
        T,
    )


def read_frames(path, count: int, sensor: str = "auto", **options) -> list:
    """The first `count` complete frames of a capture."""
    from . import io

    out = []
    for f in io.open(path, sensor=sensor, **options):
        if f.meta.get("complete"):
            out.append(f)
        if len(out) == count:
            break
    if len(out) < count:
        raise ValueError(f"hw: {path} holds {len(out)} complete frames, {count} needed")
    return out


def nnt_mm2(nnt_m: float) -> int:
    """The NNT as the array compares it: (round(nnt in mm))^2."""
    mm = int(round(nnt_m * 1000))
    return mm * mm


@dataclass
class EndToEnd:
    """One query frame through converter -> transform -> array, in the model and in the RTL."""

    prm: dict
    cfg: dict
    cycles: int
    queries: int
    model: dict
    rtl_lines: list = field(default_factory=list)
    expect_lines: list = field(default_factory=list)
    agreement: dict = field(default_factory=dict)
    rtl_seconds: float = 0.0

    def summary(self) -> dict:
        comps = self.model["computations"].astype(np.int64)
        return {
            "queries": self.queries,
            "cycles": self.cycles,
            "latency_ms_at_200MHz": self.cycles / CLOCK_HZ * 1e3,
            "computations": int(comps.sum()),
            "computations_per_query": float(comps.mean()) if comps.size else 0.0,
            "rtl_results_equal": self.agreement.get("equal"),
            "rtl_results_differ": self.agreement.get("differ"),
            "rtl_first_difference": self.agreement.get("first"),
            "rtl_seconds": round(self.rtl_seconds, 2),
        }


def end_to_end(
    bases: Sequence,
    base_poses: Sequence,
    query,
    query_pose,
    vec_dir: Path,
    prm: Optional[dict] = None,
    nnt_m: float = 0.2,
    lookahead: int = 50,
    simulator: Optional[str] = "verilator",
    ready_period: int = 0,
) -> EndToEnd:
    """Bases and the query frame (decoded Frames) with their poses; runs the model, writes the
    vectors, and (unless simulator is None) runs the RTL bench and compares."""
    prm = dict(prm or FULL)
    stores = [hw_frame(f, T).base() for f, T in zip(bases, base_poses)]
    cfg = {
        "nnt_enable": nnt_m > 0,
        "nnt_mm2": nnt_mm2(nnt_m),
        "lookahead": lookahead,
        "ready_period": ready_period,
    }
    q = hw_frame(query, query_pose)
    vec_dir = Path(vec_dir)
    vec_dir.mkdir(parents=True, exist_ok=True)
    model = q.simulate_top(prm, stores, cfg, str(vec_dir))
    e = EndToEnd(
        prm=prm, cfg=cfg, cycles=int(model["cycles"]), queries=len(model["qid"]), model=model
    )
    e.expect_lines = (vec_dir / "expect.txt").read_text().splitlines()
    if simulator:
        r = run_bench("top", vec_dir, prm, simulator, timeout=1800)
        e.rtl_lines, e.rtl_seconds = r["lines"], r["seconds"]
        e.agreement = compare_lines(e.rtl_lines, e.expect_lines)
    return e


# ---- synthesis ------------------------------------------------------------------------------


def yosys_datdir() -> str:
    tool("yosys")
    cfg = shutil.which("yosys-config")
    if cfg:
        return subprocess.run([cfg, "--datdir"], capture_output=True, text=True).stdout.strip()
    return "/usr/share/yosys"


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
    _run([tool("yosys"), "-q", "-l", "yosys.log", "synth.ys"], out, timeout, f"yosys {top}")
    seconds = time.perf_counter() - t0
    rep = parse_stat((out / "stat.txt").read_text())
    rep.update(top=top, params=prm, seconds=round(seconds, 1), yosys=_yosys_version())
    (out / "report.json").write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    return rep


def _yosys_version() -> str:
    return subprocess.run([tool("yosys"), "-V"], capture_output=True, text=True).stdout.strip()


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


# ---- logic depth per register bank, from a yosys JSON netlist -------------------------------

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


def stage_depths(netlist_json: Path, bank_of) -> list[dict]:
    """Per register bank (bank_of(reg name) -> label or None), the deepest logic feeding it:
    LUT levels, carry chains in series (a CARRY4 fed by another CARRY4's carry continues its
    chain), CARRY4 cells in series, DSP48E1 without output registers. An estimate from the
    netlist's structure, not a timing analysis (no CARRY4 timing arcs in yosys' sta)."""
    d = json.loads(Path(netlist_json).read_text())
    ((name, mod),) = [
        (k, v)
        for k, v in d["modules"].items()
        if v.get("attributes", {}).get("top") or len(d["modules"]) == 1
    ] or [next(iter(d["modules"].items()))]
    cells = mod["cells"]
    bitnames: dict = {}  # a register's bits also carry the names of wires aliasing them
    for n, nn in mod["netnames"].items():
        if n.startswith("$"):
            continue
        for b in nn["bits"]:
            if isinstance(b, int):
                bitnames.setdefault(b, []).append(n)
    driver = {}
    for cn, c in cells.items():
        for port, bits in c["connections"].items():
            if c.get("port_directions", {}).get(port) == "output":
                for b in bits:
                    if isinstance(b, int):
                        driver[b] = (cn, port)
    memo: dict = {}

    def seq(c):
        return c["type"] in _SEQ or (c["type"] == "DSP48E1" and _dsp_registered(c))

    import sys

    sys.setrecursionlimit(100000)

    def arrival(bit):
        """(lut levels, carry chains, carry4 cells, dsps) of the deepest path ending at bit."""
        if not isinstance(bit, int) or bit not in driver:
            return (0, 0, 0, 0)
        cn, port = driver[bit]
        key = (cn, port if cells[cn]["type"] == "CARRY4" else "")
        if key in memo:
            return memo[key]
        c = cells[cn]
        if seq(c):
            memo[key] = (0, 0, 0, 0)
            return memo[key]
        memo[key] = (0, 0, 0, 0)  # cycle guard (combinational loops do not exist here)
        best = [0, 0, 0, 0]
        for p, bits in c["connections"].items():
            if c.get("port_directions", {}).get(p) != "input":
                continue
            for b in bits:
                a = arrival(b)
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

    banks: dict = {}
    for cn, c in cells.items():
        if not seq(c) or not c["type"].startswith("FD"):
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
        _run([tool("yosys"), "-q", "-l", f"{top}.log", f"{top}.ys"], out, 1800, f"yosys {top}")
        rows += stage_depths(out / f"{top}.json", bank_of)
    return rows


# ---- command line (lidarnn hw ...) ----------------------------------------------------------


def full_report(run: bool = False, out: Optional[Path] = None) -> dict:
    """The full 20 x 10 design's resource table and per-bank depths; cached in out (default
    the build cache) unless run is set or nothing is cached yet."""
    out = Path(out or work_dir() / "synth-full")
    cached = out / "report.json"
    if cached.exists() and not run:
        return json.loads(cached.read_text())
    rep = synthesize(FULL, top="lidarnn_top", out=out)
    rep["stages"] = depth_report(out / "depth")
    cached.write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    return rep


def cli_report(a) -> int:
    rep = full_report(run=a.run, out=Path(a.out) if a.out else None)
    if a.json:
        print(
            json.dumps(
                {k: v for k, v in rep.items() if k != "cells"} | {"cells": rep["cells"]},
                indent=2,
                sort_keys=True,
            )
        )
    else:
        print(format_report(rep))
    return 0 if rep["fits"] else 1


def cli_simulate(a) -> int:
    import tempfile

    if not 1 <= a.bases <= FULL["bases"]:
        raise ValueError(f"--bases must be 1..{FULL['bases']} (the array holds {FULL['bases']})")
    frames = read_frames(a.input, a.bases + 1)
    poses = [np.eye(4)] * len(frames)
    if a.tum:
        poses = _poses_from_tum(a.tum, frames)
    prm = params(rows=a.rows, lanes=a.lanes)
    with tempfile.TemporaryDirectory() as tmp:
        vec = Path(a.vectors or tmp)
        e = end_to_end(
            frames[: a.bases],
            poses[: a.bases],
            frames[a.bases],
            poses[a.bases],
            vec,
            prm=prm,
            nnt_m=a.nnt,
            lookahead=a.lookahead,
            simulator=None if a.simulator == "none" else a.simulator,
        )
    s = e.summary() | {
        "input": str(a.input),
        "bases": a.bases,
        "nnt_m": a.nnt,
        "lookahead": a.lookahead,
        "rows": a.rows,
        "lanes": a.lanes,
        "brute_force_cycles": _core.hw_brute_force_cycles(
            prm, e.queries, max(len(f.valid[f.valid]) for f in frames[: a.bases])
        ),
    }
    if a.json:
        print(json.dumps(s, indent=2, sort_keys=True))
    else:
        print(
            f"{s['queries']} queries against {a.bases} bases, {a.rows} x {a.lanes} array, "
            f"NNT {a.nnt} m, look-ahead {a.lookahead}"
        )
        print(
            f"cycles {s['cycles']} ({s['latency_ms_at_200MHz']:.3f} ms at 200 MHz; brute force "
            f"{s['brute_force_cycles']} = {s['brute_force_cycles'] / CLOCK_HZ * 1e3:.2f} ms)"
        )
        print(f"computations {s['computations']} ({s['computations_per_query']:.1f} per query)")
        if s["rtl_results_equal"] is not None:
            print(
                f"RTL ({a.simulator}) vs model: {s['rtl_results_equal']} of {s['queries']} results "
                f"equal bit for bit (ids, squared distances, counts, cycles); "
                f"{s['rtl_seconds']} s simulation"
            )
    return 0 if not s["rtl_results_differ"] else 1


def _poses_from_tum(path, frames) -> list:
    rows = np.loadtxt(path, ndmin=2)
    out = []
    for f in frames:
        t = f.stamp_ns[f.stamp_ns > 0].min() * 1e-9
        r = rows[np.argmin(np.abs(rows[:, 0] - t))]
        x, y, z, w = r[4:8]
        T = np.eye(4)
        T[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        T[:3, 3] = r[1:4]
        out.append(T)
    return out


def add_parser(sub) -> None:
    """The `lidarnn hw` subcommand (registered by cli.py)."""
    s = sub.add_parser(
        "hw",
        help="the hardware twin: synthesis report, RTL simulation",
        description="The paper's FPGA pipeline as RTL (hw/): resources from yosys "
        "and frames through the RTL simulation, held bit for bit "
        "against the C++ integer model.",
    )
    hs = s.add_subparsers(dest="hw_command", required=True, metavar="HW_COMMAND")
    r = hs.add_parser("report", help="resource table of the 20 x 10 design vs the XC7K325T")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.add_argument("--run", action="store_true", help="synthesise again (minutes) even if cached")
    r.add_argument("--out", help="synthesis folder (default: the build cache)")
    r.set_defaults(func=cli_report)
    m = hs.add_parser("simulate", help="one frame through converter -> transform -> array (RTL)")
    m.add_argument(
        "input",
        help="capture (pcap, bag): the first BASES complete frames are the "
        "bases, the next one the query frame",
    )
    m.add_argument("--bases", type=int, default=2, help="base frames, 1..5 (default 2)")
    m.add_argument("--nnt", type=float, default=0.2, help="NNT in metres (0: brute force)")
    m.add_argument("--lookahead", type=int, default=50, help="rounds after the NNT hit (50)")
    m.add_argument("--rows", type=int, default=20, help="i: query entries (20)")
    m.add_argument("--lanes", type=int, default=10, help="k: data entries (10)")
    m.add_argument("--tum", help="poses (TUM) of the frames; default: identity (static sensor)")
    m.add_argument("--simulator", choices=["verilator", "iverilog", "none"], default="verilator")
    m.add_argument("--vectors", help="keep the vector files in this folder")
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.set_defaults(func=cli_simulate)


# ---- precision against the float engines ----------------------------------------------------


def precision_vs_float(
    bases: Sequence,
    base_poses: Sequence,
    query,
    query_pose,
    nnt_m: float = 0.2,
    lookahead: int = 50,
) -> dict:
    """What the integer formats cost, on one query frame:
    * coordinates: the hardware's world points (mm) against float64 (the calibration's formula
      in float64, then the pose in float64) and against the float path the engines use (the
      decoder's float32 xyz, pose in float64): max and RMS per axis, mm;
    * nearest neighbours: the integer exact search (brute force over every base point) against
      the float exact engine, and the integer paper search against the float paper engine:
      queries whose answer (base, cell) differs, and by how much the integer answer is farther
      (float distance to the integer's point minus the float answer's distance, mm)."""
    from .nn import NearestNeighbors

    prm = params(bases=max(1, len(bases)))
    prm["bases"] = FULL["bases"]
    hq = hw_frame(query, query_pose)
    sensor_mm, world_mm = hq.points()
    v = np.asarray(query.valid, dtype=bool).reshape(-1)
    T = np.asarray(query_pose if query_pose is not None else np.eye(4), dtype=np.float64)
    # float64 reference of the conversion
    rings, cols = query.valid.shape
    chan = np.repeat(np.asarray(query.channel_of_ring, dtype=np.uint8), cols)
    ref_s = _core.convert_reference(
        np.ascontiguousarray(query.raw_distance.reshape(-1), dtype=np.uint16),
        np.ascontiguousarray(chan),
        np.ascontiguousarray(np.where(v, query.azimuth_cdeg.reshape(-1), 0), dtype=np.uint16),
        dict(query.calibration),
    )
    ref_w = (np.asarray(ref_s, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]) * 1000.0
    flt_w = (query.xyz.reshape(-1, 3).astype(np.float64) @ T[:3, :3].T + T[:3, 3]) * 1000.0
    e_ref = world_mm[v] - ref_w[v]
    e_flt = world_mm[v] - flt_w[v]
    out = {
        "points": int(v.sum()),
        "coord_err_vs_float64_mm": {
            "max": float(np.abs(e_ref).max()),
            "rms": float(np.sqrt((e_ref**2).mean())),
        },
        "coord_err_vs_float_path_mm": {
            "max": float(np.abs(e_flt).max()),
            "rms": float(np.sqrt((e_flt**2).mean())),
        },
    }
    # nearest neighbours
    stores = [hw_frame(f, P).base() for f, P in zip(bases, base_poses)]
    qid, pos, xyz = hq.queries()
    base_world = [
        (f.xyz.reshape(-1, 3).astype(np.float64) @ np.asarray(P)[:3, :3].T + np.asarray(P)[:3, 3])
        for f, P in zip(bases, base_poses)
    ]
    qf = flt_w[qid] / 1000.0
    for name, method, cfg in (
        ("exact", "exact", {"nnt_enable": False, "lookahead": 50}),
        (
            "paper",
            "paper",
            {"nnt_enable": nnt_m > 0, "nnt_mm2": nnt_mm2(nnt_m), "lookahead": lookahead},
        ),
    ):
        integer = _core.hw_array_reference(prm, stores, cfg, qid, pos, xyz)
        eng = NearestNeighbors(
            bases,
            base_poses,
            engine=method,
            nnt_m=nnt_m if method == "paper" else None,
            lookahead=lookahead,
        )
        fl = eng.query_frame(query, T)
        fb, fi = fl.base[qid, 0], fl.index[qid, 0]
        ib, ic = integer["base"].astype(np.int64), integer["cell"].astype(np.int64)
        differ = (fb != ib) | (fi != ic)
        # float distance of the integer's answer
        p_int = (
            np.stack([base_world[b][c] for b, c in zip(ib, ic)]) if len(ib) else np.zeros((0, 3))
        )
        d_int = np.sqrt(((p_int - qf) ** 2).sum(1))
        d_flt = np.sqrt(fl.sq_dist_m2[qid, 0])
        excess = (d_int - d_flt) * 1000.0
        out[f"nn_{name}"] = {
            "queries": int(len(qid)),
            "differ": int(differ.sum()),
            "differ_fraction": float(differ.mean()) if len(qid) else 0.0,
            "excess_mm_max": float(excess[differ].max()) if differ.any() else 0.0,
            "excess_mm_mean_of_differing": float(excess[differ].mean()) if differ.any() else 0.0,
            "excess_mm_max_abs": float(np.abs(excess).max()) if len(qid) else 0.0,
        }
    return out
