"""The hardware twin: build and run the RTL test benches, compare them with the C++ integer
model, synthesise with yosys and report resources against the XC7K325T.

The C++ model (``cpp/lidarnn/hw``) is the single source of truth: it writes every test bench's
input files and the results it expects; the benches write what the RTL produced; both are
compared line for line (ids, squared distances, counts and cycles).

One module per concern: ``design`` (sources, parameters, clock), ``tools`` (the external tools
and folders), ``frames`` (frames as the hardware takes them), ``benches`` (the RTL test benches,
end to end), ``synthesis`` (yosys and the resource table), ``depth`` (logic depth per register
bank), ``precision`` (the integer formats against the float engines) and ``commands`` (the
``lidarnn hw`` subcommands). Every name is also reachable as ``lidarnn.hw.<name>``.
"""

from .benches import BENCHES, EndToEnd, build_bench, compare_lines, end_to_end, run_bench
from .commands import add_parser, cli_report, cli_simulate, full_report
from .depth import DEPTH_UNITS, depth_report, stage_depths
from .design import CLOCK_HZ, FRONT, FULL, RTL, params
from .frames import hw_frame, nnt_mm2, poses_at_frames, read_frames
from .precision import precision_vs_float
from .synthesis import DEVICE, default_tables, format_report, parse_stat, synthesize
from .tools import HwError, hw_dir, run_tool, tool, work_dir, yosys_datdir, yosys_version

__all__ = [
    "BENCHES",
    "CLOCK_HZ",
    "DEPTH_UNITS",
    "DEVICE",
    "EndToEnd",
    "FRONT",
    "FULL",
    "HwError",
    "RTL",
    "add_parser",
    "build_bench",
    "cli_report",
    "cli_simulate",
    "compare_lines",
    "default_tables",
    "depth_report",
    "end_to_end",
    "format_report",
    "full_report",
    "hw_dir",
    "hw_frame",
    "nnt_mm2",
    "params",
    "parse_stat",
    "poses_at_frames",
    "precision_vs_float",
    "read_frames",
    "run_bench",
    "run_tool",
    "stage_depths",
    "synthesize",
    "tool",
    "work_dir",
    "yosys_datdir",
    "yosys_version",
]
