"""Shared fixtures: the real-data folder, and small simulated captures made once per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def data_dir() -> Path:
    return Path(os.environ.get("LIDARNN_DATA", REPO.parent / "shared" / "data"))


def real_file(rel: str) -> Path:
    """A file of the real captures, or skip (fail under CI=true) when it is absent."""
    p = data_dir() / rel
    if not p.exists():
        if os.environ.get("CI") == "true":
            pytest.fail(f"real data missing under CI: {p}")
        pytest.skip(f"real data not found: {p} (set LIDARNN_DATA)")
    return p


@pytest.fixture(scope="session")
def sim_single(tmp_path_factory):
    """3 revolutions, single return, with the per-point truth."""
    from lidarnn.sim import simulate_truth

    path = tmp_path_factory.mktemp("sim") / "single.pcap"
    truth = simulate_truth(path, frames=3, seed=11, speed_mps=8.0, yaw_rate_dps=20.0)
    return path, truth


@pytest.fixture(scope="session")
def sim_dual(tmp_path_factory):
    from lidarnn.sim import simulate_truth

    path = tmp_path_factory.mktemp("sim") / "dual.pcap"
    truth = simulate_truth(path, frames=2, seed=12, dual=True)
    return path, truth
