"""Arguments checked before they reach the core: a value of the wrong type or out of range is one
``lidarnn.Error`` naming the argument, not nanobind's TypeError or an overflow."""

from __future__ import annotations

import numpy as np

from . import _core


def integer(name: str, v, lo: int = -(2**31), hi: int = 2**31 - 1) -> int:
    """An integer in [lo, hi] (int32 by default, as C++ takes it); bool is not an integer here."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise _core.Error(f"{name} must be an integer, got {v!r}")
    if not lo <= int(v) <= hi:
        raise _core.Error(f"{name} must be in {lo}..{hi}, got {v}")
    return int(v)


def real(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise _core.Error(f"{name} must be a number, got {v!r}")
    return float(v)
