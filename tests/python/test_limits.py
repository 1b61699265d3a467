"""Issue E, limits: pathological inputs keep every engine's distance computations per query
within the stated worst case (every valid base point once: the paper's t = p n / (i k) in
computations; the k-d tree twice that: its k-NN pass, then, when ties run past it, a radius pass
that finds every tied point), counted, not timed."""

from __future__ import annotations

import numpy as np
import pytest

import lidarnn
from lidarnn.frame import Frame


def _frame(xyz: np.ndarray) -> Frame:
    r, c, _ = xyz.shape
    return Frame(
        xyz=xyz.astype(np.float32),
        valid=np.ones((r, c), bool),
        intensity=np.zeros((r, c), np.uint8),
        stamp_ns=np.zeros((r, c), np.int64),
    )


def _sphere(radius_m: float, rings: int = 16, columns: int = 900) -> np.ndarray:
    el = np.radians(np.linspace(-15, 15, rings))[:, None]
    az = np.radians(np.arange(columns) * 360.0 / columns)[None, :]
    return np.stack(
        [
            radius_m * np.cos(el) * np.cos(az),
            -radius_m * np.cos(el) * np.sin(az),
            radius_m * np.sin(el) * np.ones_like(az),
        ],
        axis=-1,
    )


CASES = {
    "every cell valid at max range": lambda: _sphere(200.0),
    "all identical points": lambda: np.full((16, 900, 3), [3.0, -2.0, 0.5]),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("method", ["exact", "kdtree", "paper", "brute"])
def test_computations_within_the_worst_case(case, method):
    base = _frame(CASES[case]())
    bases = [base] * 3
    poses = [np.eye(4)] * 3
    worst = 3 * base.valid.sum() * (2 if method == "kdtree" else 1)
    rng = np.random.default_rng(3)
    q = np.concatenate(
        [
            rng.uniform(-250, 250, (200, 3)),  # anywhere, near and far
            base.xyz.reshape(-1, 3)[::97].astype(np.float64),
        ]
    )
    nn = lidarnn.NearestNeighbors(bases, poses, engine=method)
    r = nn.query(q)
    assert r.computations.max() <= worst, (method, case, r.computations.max(), worst)
    assert r.found.all()
    ref = lidarnn.NearestNeighbors(bases, poses, engine="brute").query(q)
    if method != "paper":  # the paper engine is allowed its misses
        assert (r.sq_dist_m2 == ref.sq_dist_m2).all()
        assert (r.base == ref.base).all() and (r.index == ref.index).all()
