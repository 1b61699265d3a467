"""Benchmarks behind ``lidarnn bench`` and bench/*.py: medians over repetitions, peers measured
in the same run.

frontend: the conversion kernels and decoding (``lidarnn bench convert|decode``);
nn:       the NN engines and ICP-like iterations against peers (``lidarnn bench nn``);
results:  the machine a run was measured on, and its JSON file.
"""

from __future__ import annotations

from .frontend import bench_convert, bench_decode, print_table, run
from .results import machine, write_json

__all__ = ["bench_convert", "bench_decode", "machine", "print_table", "run", "write_json"]
