"""lidarnn.frame: a frame's start_ns, end_ns and complete, set by every producer and agreeing with
the meta keys (stamp_ns, end_stamp_ns, complete) its producer still writes."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

import lidarnn
from lidarnn import formats
from lidarnn.frame import Frame
from lidarnn.odometry import Odometry, frame_stamp_ns, reproject


def _times(f: Frame) -> tuple:
    return f.start_ns, f.end_ns, f.complete


def _check_types(f: Frame) -> None:
    assert type(f.start_ns) is int and type(f.end_ns) is int and type(f.complete) is bool, (
        type(f.start_ns),
        type(f.end_ns),
        type(f.complete),
    )


def _agree_with_meta(f: Frame) -> None:
    _check_types(f)
    assert _times(f) == (f.meta["stamp_ns"], f.meta["end_stamp_ns"], f.meta["complete"])


def test_decoded_frames_carry_their_times(sim_single):
    path, _ = sim_single
    frames = list(lidarnn.open(path))
    assert len(frames) >= 3
    for f in frames:
        _agree_with_meta(f)
        stamped = f.stamp_ns[f.stamp_ns != 0]
        # the first and the last firing stored (a firing's stamp is its first laser's)
        assert f.start_ns == stamped.min() and f.start_ns < f.end_ns <= stamped.max(), f.index
    complete = [f.complete for f in frames]
    assert any(complete) and not all(complete), complete  # the partial first or last sweep
    st = np.array([f.start_ns for f in frames if f.complete])
    assert np.all(np.diff(st) > 0.09e9) and np.all(np.diff(st) < 0.11e9)  # 600 rpm


def test_dual_return_frames_carry_the_same_times(sim_dual):
    path, _ = sim_dual
    for f in lidarnn.open(path):
        assert f.second is not None
        _agree_with_meta(f)
        _agree_with_meta(f.second)
        assert _times(f.second) == _times(f)


def test_sequence_frames_carry_their_times(tmp_path, sim_single):
    path, _ = sim_single
    decoded = [f for f in lidarnn.open(path) if f.complete]
    for f in decoded:
        formats.write_frame(tmp_path / f"{f.start_ns}.pcd", f)
    frames = list(lidarnn.open(tmp_path))
    assert len(frames) == len(decoded)
    period_ns = int(np.median(np.diff([f.start_ns for f in decoded])))
    for a, f in zip(decoded, frames):
        _agree_with_meta(f)
        assert f.complete
        # the file name is the stamp; the sweep lasts one period of the sequence
        assert f.start_ns == a.start_ns
        assert abs(f.end_ns - f.start_ns - period_ns) < 0.01 * period_ns


def test_organized_cloud_times(sim_single):
    path, _ = sim_single
    f = next(f for f in lidarnn.open(path) if f.complete)
    stamps = f.stamp_ns[f.valid].astype(np.int64)
    g = lidarnn.organize(f.points(), stamp_ns=stamps)
    _check_types(g)
    placed = g.stamp_ns[g.valid]
    assert g.start_ns == placed.min() and g.end_ns == placed.max() and g.complete
    assert stamps.min() <= g.start_ns < g.end_ns <= stamps.max()
    assert set(g.meta) == {"collisions", "dropped"}  # meta keeps its keys, no new ones
    # without stamps: no time, a whole sweep
    h = lidarnn.organize(f.points())
    _check_types(h)
    assert _times(h) == (0, 0, True)


def test_reprojected_frame_keeps_its_times(sim_single):
    path, _ = sim_single
    frames = [f for f in lidarnn.open(path) if f.complete]
    like = frames[0]
    moved = replace(frames[1], start_ns=frames[1].start_ns + 7, complete=False)
    out = reproject(moved, like)
    assert out.shape == like.shape
    _check_types(out)
    assert _times(out) == _times(moved)
    # an organized cloud (no time keys in meta) on another grid
    g = lidarnn.organize(
        frames[1].points(), columns=1795, stamp_ns=frames[1].stamp_ns[frames[1].valid]
    )
    out = reproject(g, like)
    assert _times(out) == _times(g) and "stamp_ns" not in out.meta


def test_frame_fills_its_times_from_meta_else_from_the_stamps():
    rng = np.random.default_rng(21)
    shape = (4, 10)
    stamps = rng.integers(1_000, 2_000, shape).astype(np.int64)
    stamps[0, 0] = 0  # a cell no firing reached
    grids = dict(
        xyz=np.zeros((*shape, 3), np.float32),
        valid=np.ones(shape, bool),
        intensity=np.zeros(shape, np.uint8),
        stamp_ns=stamps,
    )
    f = Frame(**grids, meta={"stamp_ns": 5, "end_stamp_ns": 9, "complete": False})
    _check_types(f)
    assert _times(f) == (5, 9, False)
    f = Frame(**grids)
    assert _times(f) == (int(stamps[stamps != 0].min()), int(stamps.max()), True)
    f = Frame(**grids, meta={"stamp_ns": 5_000})  # a start after every point: end not before
    assert _times(f) == (5_000, 5_000, True)
    f = Frame(**grids, start_ns=3, end_ns=4, complete=False, meta={"stamp_ns": 5})
    assert _times(f) == (3, 4, False)  # given fields are kept
    assert _times(replace(f, start_ns=8)) == (8, 4, False)


def test_npz_keeps_the_times(tmp_path, sim_single):
    path, _ = sim_single
    f = next(f for f in lidarnn.open(path) if not f.complete)
    f = replace(f, start_ns=f.start_ns + 1)  # differs from meta: the field is what is written
    formats.write_frame(tmp_path / "f.npz", f)
    back = formats.read_frame_npz(tmp_path / "f.npz")
    _check_types(back)
    assert _times(back) == _times(f) and back.meta == f.meta
    formats.write_archive(tmp_path / "a.npz", [f, f])
    assert [_times(b) for b in formats.read_archive(tmp_path / "a.npz")] == [_times(f)] * 2
    # an npz without them: from meta
    arrays = formats._frame_arrays(f)
    for key in ("start_ns", "end_ns", "complete"):
        del arrays[key]
    np.savez_compressed(tmp_path / "old.npz", **arrays)
    old = formats.read_frame_npz(tmp_path / "old.npz")
    assert _times(old) == (f.meta["stamp_ns"], f.meta["end_stamp_ns"], f.meta["complete"])


def test_odometry_takes_the_frame_times(sim_single):
    path, _ = sim_single
    frames = [f for f in lidarnn.open(path) if f.complete]
    odo = Odometry()
    odo.register(frames[0])
    later = replace(frames[1], start_ns=frames[1].start_ns + 1_000)
    assert odo.register_frame(later).stamp_ns == later.start_ns
    partial = replace(frames[2], complete=False)
    r = odo.register_frame(partial)
    assert not r.ok and "incomplete" in r.flag
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert frame_stamp_ns(later) == later.start_ns
    assert any(
        issubclass(w.category, DeprecationWarning) and "frame.start_ns" in str(w.message)
        for w in caught
    )


def test_frame_stamp_ns_warns():
    f = lidarnn.organize(np.zeros((0, 3), np.float32))
    with pytest.warns(DeprecationWarning, match="frame.start_ns"):
        assert frame_stamp_ns(f) == f.start_ns
