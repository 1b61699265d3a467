"""The design the twin models: its RTL sources, elaboration parameters and clock."""

from __future__ import annotations

CLOCK_HZ = 200e6  # the paper's clock; latencies are cycles / CLOCK_HZ, not a timing claim

# Sources relative to hw/: the NN array, then the front end (converter, transform) and the top.
RTL = ["rtl/nn_fifo.v", "rtl/nn_row.v", "rtl/nn_array.v"]
FRONT = ["rtl/coord_convert.v", "rtl/pose_transform.v", "rtl/lidarnn_top.v"]
# The paper's design: 20 x 10 array, 5 bases, 16-bit storage positions.
FULL = {"rows": 20, "lanes": 10, "bases": 5, "addr_bits": 16, "qfifo_depth": 8, "rfifo_depth": 8}


def params(**overrides) -> dict:
    """FULL with the given parameters changed."""
    p = dict(FULL)
    p.update(overrides)
    return p
