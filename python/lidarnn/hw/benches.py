"""The RTL test benches: build once per design and parameters, run on the C++ model's vectors,
compare line for line; one query frame end to end through the full design."""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .design import CLOCK_HZ, FRONT, FULL, RTL
from .frames import hw_frame, nnt_mm2
from .tools import HwError, hw_dir, run_tool, tool, work_dir, yosys_datdir

BENCHES = {
    "array": (RTL + ["tb/common/tb_memory.v", "tb/array/tb_array.v"], "tb_array"),
    "top": (RTL + FRONT + ["tb/common/tb_memory.v", "tb/top/tb_top.v"], "tb_top"),
    "convert": (["rtl/coord_convert.v", "tb/convert/tb_convert.v"], "tb_convert"),
    "transform": (["rtl/pose_transform.v", "tb/transform/tb_transform.v"], "tb_transform"),
}
# the benches' names of the design parameters (tb_array, tb_top)
_VPARAM = {
    "rows": "ROWS",
    "lanes": "LANES",
    "bases": "BASES",
    "addr_bits": "AB",
    "qfifo_depth": "QFD",
    "rfifo_depth": "RFD",
}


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
            run_tool(cmd, out, 600, f"iverilog {bench}")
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
            run_tool(cmd, out, 1200, f"verilator {bench}")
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
    log = run_tool(cmd, Path(vec_dir), timeout, f"{simulator} {bench} simulation")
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
