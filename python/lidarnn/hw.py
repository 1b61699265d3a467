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
DEVICE = {"name": "XC7K325T", "lut": 203800, "ff": 407600, "dsp": 840, "bram": 445,
          "carry4": 203800 // 4}

RTL = ["rtl/nn_fifo.v", "rtl/nn_row.v", "rtl/nn_array.v"]
FRONT = ["rtl/coord_convert.v", "rtl/pose_transform.v", "rtl/lidarnn_top.v"]
BENCHES = {
    "array": (RTL + ["tb/common/tb_memory.v", "tb/array/tb_array.v"], "tb_array"),
    "top": (RTL + FRONT + ["tb/common/tb_memory.v", "tb/top/tb_top.v"], "tb_top"),
    "convert": (["rtl/coord_convert.v", "tb/convert/tb_convert.v"], "tb_convert"),
    "transform": (["rtl/pose_transform.v", "tb/transform/tb_transform.v"], "tb_transform"),
}
FULL = {"rows": 20, "lanes": 10, "bases": 5, "addr_bits": 16, "qfifo_depth": 8, "rfifo_depth": 8}
_VPARAM = {"rows": "ROWS", "lanes": "LANES", "bases": "BASES", "addr_bits": "AB",
           "qfifo_depth": "QFD", "rfifo_depth": "RFD"}
_RTL_PARAM = {"rows": "ROWS", "lanes": "LANES", "bases": "BASES", "addr_bits": "AB",
              "qfifo_depth": "QFIFO_DEPTH", "rfifo_depth": "RFIFO_DEPTH"}


class HwError(RuntimeError):
    """A tool is missing or a simulation/synthesis failed."""


def hw_dir() -> Path:
    """hw/ (RTL, benches, synthesis scripts): $LIDARNN_HW_DIR, the installed copy, or the checkout."""
    env = os.environ.get("LIDARNN_HW_DIR")
    for p in ([Path(env)] if env else []) + [Path(__file__).parent / "hw",
                                             Path(__file__).resolve().parents[2] / "hw"]:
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
        raise HwError(f"{name} not found: install it (Debian 12: apt-get install verilator iverilog yosys)")
    return path


def _run(cmd: Sequence[str], cwd: Path, timeout: float, what: str) -> str:
    try:
        r = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        raise HwError(f"{what}: timed out after {timeout:.0f} s") from e
    if r.returncode != 0:
        raise HwError(f"{what} failed (exit {r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r.stdout + r.stderr


def params(**overrides) -> dict:
    p = dict(FULL)
    p.update(overrides)
    return p


def build_bench(bench: str, prm: dict, simulator: str = "iverilog",
                netlist: Optional[Path] = None) -> list[str]:
    """Compile a bench once per (bench, parameters, simulator, sources); returns the command
    that runs it (in a directory holding its vector files)."""
    files, top = BENCHES[bench]
    hw = hw_dir()
    srcs = [hw / f for f in files]
    defines = []
    if netlist is not None:  # gate level: the netlist replaces the RTL of the design under test
        srcs = [Path(netlist), Path(yosys_datdir()) / "xilinx" / "cells_sim.v"] + \
            [hw / f for f in files if f.startswith("tb/")]
        defines = ["GATE"]
    h = hashlib.sha1()
    for s in srcs:
        h.update(s.read_bytes())
    h.update(json.dumps([bench, prm, simulator, defines], sort_keys=True).encode())
    out = work_dir() / f"{bench}-{simulator}-{h.hexdigest()[:12]}"
    gparams = {_VPARAM[k]: v for k, v in prm.items() if k in _VPARAM} if bench in ("array", "top") else {}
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
            cmd = [tool("verilator"), "--binary", "--timing", "-O3", "-Wno-fatal", "-Wno-lint",
                   "-Wno-style", "-j", "2", "--top-module", top, "-Mdir", str(out),
                   "-CFLAGS", "-O1"]
            cmd += [f"-G{k}={v}" for k, v in gparams.items()]
            cmd += [f"-D{d}" for d in defines] + [str(s) for s in srcs]
            _run(cmd, out, 1200, f"verilator {bench}")
        return [str(exe)]
    raise HwError(f"unknown simulator {simulator!r} (iverilog or verilator)")


def run_bench(bench: str, vec_dir: Path, prm: dict, simulator: str = "iverilog",
              netlist: Optional[Path] = None, timeout: float = 600) -> dict:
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
        first = {"line": i, "rtl": got[i] if i < len(got) else None,
                 "model": expect[i] if i < len(expect) else None}
    return {"lines": n, "equal": n - len(bad), "differ": len(bad), "first": first}


# ---- frames as the hardware sees them -------------------------------------------------------

def hw_frame(frame, pose=None) -> "_core.HwFrame":
    """A decoded Frame (with its raw grid and calibration) and its pose (4 x 4, default I)."""
    if frame.raw_distance is None or frame.azimuth_cdeg is None or frame.calibration is None:
        raise ValueError("hw: the frame has no raw grid (decode it from a capture)")
    T = np.eye(4) if pose is None else np.ascontiguousarray(pose, dtype=np.float64)
    return _core.HwFrame(np.ascontiguousarray(frame.raw_distance, dtype=np.uint16),
                         np.ascontiguousarray(frame.azimuth_cdeg, dtype=np.uint16),
                         np.ascontiguousarray(frame.valid, dtype=np.uint8),
                         np.ascontiguousarray(frame.channel_of_ring, dtype=np.uint8),
                         dict(frame.calibration), T)


def read_frames(path, count: int, sensor: str = "auto", **options) -> list:
    """The first `count` complete frames of a capture."""
    from . import io
    out = []
    for f in io.open(path, sensor=sensor, **options):
        if f.complete:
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
        return {"queries": self.queries, "cycles": self.cycles,
                "latency_ms_at_200MHz": self.cycles / CLOCK_HZ * 1e3,
                "computations": int(comps.sum()),
                "computations_per_query": float(comps.mean()) if comps.size else 0.0,
                "rtl_results_equal": self.agreement.get("equal"),
                "rtl_results_differ": self.agreement.get("differ"),
                "rtl_first_difference": self.agreement.get("first"),
                "rtl_seconds": round(self.rtl_seconds, 2)}


def end_to_end(bases: Sequence, base_poses: Sequence, query, query_pose, vec_dir: Path,
               prm: Optional[dict] = None, nnt_m: float = 0.2, lookahead: int = 50,
               simulator: Optional[str] = "verilator", ready_period: int = 0) -> EndToEnd:
    """Bases and the query frame (decoded Frames) with their poses; runs the model, writes the
    vectors, and (unless simulator is None) runs the RTL bench and compares."""
    prm = dict(prm or FULL)
    stores = [hw_frame(f, T).base() for f, T in zip(bases, base_poses)]
    cfg = {"nnt_enable": nnt_m > 0, "nnt_mm2": nnt_mm2(nnt_m), "lookahead": lookahead,
           "ready_period": ready_period}
    q = hw_frame(query, query_pose)
    vec_dir = Path(vec_dir)
    vec_dir.mkdir(parents=True, exist_ok=True)
    model = q.simulate_top(prm, stores, cfg, str(vec_dir))
    e = EndToEnd(prm=prm, cfg=cfg, cycles=int(model["cycles"]), queries=len(model["qid"]),
                 model=model)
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


def synthesize(prm: Optional[dict] = None, top: str = "lidarnn_top", out: Optional[Path] = None,
               netlist: bool = False, timeout: float = 3600) -> dict:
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
    script = [f"read_verilog -defer {' '.join(str(hw / f) for f in files)}",
              f"chparam {chparams} {top}",
              f"hierarchy -check -top {top}",
              "synth_xilinx -family xc7 -noiopad -flatten",
              "tee -o stat.txt stat",
              "tee -o ltp.txt ltp -noff"]
    if netlist:
        script.append("write_verilog -noattr netlist.v")
    (out / "synth.ys").write_text("\n".join(script) + "\n")
    t0 = time.perf_counter()
    _run([tool("yosys"), "-q", "-l", "yosys.log", "synth.ys"], out, timeout, f"yosys {top}")
    seconds = time.perf_counter() - t0
    rep = parse_stat((out / "stat.txt").read_text())
    rep.update(depth=parse_ltp((out / "ltp.txt").read_text()), top=top, params=prm,
               seconds=round(seconds, 1), yosys=_yosys_version())
    (out / "report.json").write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    return rep


def _yosys_version() -> str:
    return subprocess.run([tool("yosys"), "-V"], capture_output=True, text=True).stdout.strip()


# LUT-equivalents of the LUT-based primitives (each is built from 6-input LUTs in a SLICEM)
_LUT_CELLS = {"LUT1": 1, "LUT2": 1, "LUT3": 1, "LUT4": 1, "LUT5": 1, "LUT6": 1, "LUT6_2": 1,
              "SRL16E": 1, "SRLC32E": 1, "RAM32X1D": 2, "RAM64X1D": 2, "RAM128X1D": 4,
              "RAM32M": 4, "RAM64M": 4, "RAM32X1S": 1, "RAM64X1S": 1, "RAM128X1S": 2,
              "RAM256X1S": 4}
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
    rep = {"lut": lut, "ff": ff, "dsp": dsp, "bram": bram, "carry4": carry4,
           "lutram": sum(n * _LUT_CELLS[c] for c, n in cells.items() if c.startswith("RAM") and c in _LUT_CELLS),
           "cells": cells, "device": DEVICE["name"]}
    rep["utilisation"] = {k: rep[k] / DEVICE[k] for k in ("lut", "ff", "dsp", "bram", "carry4")}
    rep["fits"] = all(rep[k] <= DEVICE[k] for k in ("lut", "ff", "dsp", "bram", "carry4"))
    return rep


def parse_ltp(text: str) -> dict:
    """yosys `ltp -noff`: the longest path in cells between flip-flops (or ports)."""
    m = re.search(r"Longest topological path in \S+ \(length=(\d+)\)", text)
    path = re.findall(r"^\s+\d+:\s+(\S+)", text, re.M)
    return {"longest_path_cells": int(m.group(1)) if m else None, "path": path[:60]}


def format_report(rep: dict) -> str:
    rows = [("LUT", "lut"), ("FF", "ff"), ("DSP48E1", "dsp"), ("BRAM36", "bram"), ("CARRY4", "carry4")]
    lines = [f"yosys synth_xilinx -family xc7, top {rep['top']}, "
             f"{rep['params']['rows']} x {rep['params']['lanes']} array, {rep['params']['bases']} bases",
             f"{'resource':<10}{'used':>10}{DEVICE['name']:>12}{'use':>8}"]
    for name, k in rows:
        v = rep[k]
        lines.append(f"{name:<10}{v:>10g}{DEVICE[k]:>12}{100 * v / DEVICE[k]:>7.1f}%")
    lines.append(f"fits: {'yes' if rep['fits'] else 'NO'}")
    stages = rep.get("stages")
    if stages:
        lines.append("logic depth per register bank (estimate from the netlist: LUT levels, carry "
                     "chains and CARRY4 cells in series; not a timing analysis)")
        for s in stages:
            lines.append(f"  {s['bank']:<16} luts {s['lut_levels']:>2}  chains {s['carry_chains']}  "
                         f"carry4 {s['carry4_cells']:>2}  dsp {s['dsp']}")
    lines.append("No timing closure or power is claimed: that needs the vendor tools and a board.")
    return "\n".join(lines)
