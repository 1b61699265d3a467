"""The Rerun view (lidarnn.viewer): decode and odometry runs recorded headless to .rrd files,
read back with rerun's own RRD reader: the entities, one row a frame, and the colours that
show which base answered each query."""

from __future__ import annotations

import collections
import subprocess
import sys

import numpy as np
import pytest

import lidarnn

rr = pytest.importorskip("rerun", reason="the viewer's tests need rerun-sdk (the test extra)")


def rows_by_entity(path) -> dict[str, int]:
    from rerun.chunk import RrdReader

    rows = collections.Counter()
    for chunk in RrdReader(path).stream():
        rows[chunk.entity_path] += chunk.num_rows
    return dict(rows)


def column(path, entity: str, name: str) -> list:
    """Every row's value of one component column (e.g. "Points3D:colors") of an entity."""
    from rerun.chunk import RrdReader

    out = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            out += batch.column(batch.schema.names.index(name)).to_pylist()
    return out


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    from lidarnn.sim import simulate

    path = tmp_path_factory.mktemp("view") / "d.pcap"
    simulate(path, frames=4, seed=2, speed_mps=8.0)
    return path


def test_decode_records_every_frame(capture, tmp_path):
    rrd = tmp_path / "decode.rrd"
    r = subprocess.run(
        [sys.executable, "-m", "lidarnn", "decode", str(capture), "--rerun", str(rrd)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    frames = [f for f in lidarnn.open(capture) if f.complete]
    assert rows_by_entity(rrd)["/sensor/points"] == len(frames)
    positions = column(rrd, "/sensor/points", "Points3D:positions")
    assert [len(p) for p in positions] == [f.num_valid for f in frames]


def test_odometry_view_colours_each_query_by_its_base(tmp_path):
    from lidarnn.viewer import BASE_COLOURS, NO_MATCH, View

    rng = np.random.default_rng(3)
    frame = lidarnn.Frame(
        xyz=rng.normal(size=(2, 3, 3)).astype(np.float32),
        valid=np.ones((2, 3), bool),
        intensity=np.zeros((2, 3), np.uint8),
        stamp_ns=np.full((2, 3), 5, np.int64),
        index=7,
    )
    q = rng.normal(size=(4, 3))
    bases = [(0, np.eye(4), rng.normal(size=(10, 3))), (3, np.eye(4), rng.normal(size=(8, 3)))]
    rrd = tmp_path / "odo.rrd"
    with View("test", path=rrd) as v:
        v.odometry(frame, np.eye(4), {"search": 1.5}, q, np.array([0, 1, -1, 1]), None, bases)
        v.odometry(frame, np.eye(4), {"search": 1.0}, q, None, np.array([1, 50, 9, 0]), bases,
                   colour_by="computations")  # fmt: skip
    rows = rows_by_entity(rrd)
    assert rows["/world/scan"] == 2 and rows["/world/trajectory"] == 2
    assert rows["/world/bases/0"] == 2 and rows["/world/bases/3"] == 2
    assert rows["/stages/search"] == 2 and rows["/nn/computations_mean"] == 1
    by_base = np.array(column(rrd, "/world/scan", "Points3D:colors")[0], dtype=np.uint32)
    rgba = lambda c: (int(c[0]) << 24) | (int(c[1]) << 16) | (int(c[2]) << 8) | 255  # noqa: E731
    assert by_base.tolist() == [rgba(BASE_COLOURS[0]), rgba(BASE_COLOURS[1]), rgba(NO_MATCH),
                                rgba(BASE_COLOURS[1])]  # fmt: skip


def test_odometry_records_the_run_coloured_by_base(capture, tmp_path):
    from lidarnn.viewer import BASE_COLOURS, NO_MATCH

    rrd = tmp_path / "odo.rrd"
    r = subprocess.run(
        [sys.executable, "-m", "lidarnn", "odometry", str(capture), "-o", str(tmp_path / "t.tum"),
         "--rerun", str(rrd)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    registered = len([f for f in lidarnn.open(capture) if f.complete])
    rows = rows_by_entity(rrd)
    assert rows["/world/trajectory"] == registered and rows["/world/scan"] == registered - 1
    assert rows["/stages/search"] == registered and any(k.startswith("/world/bases/") for k in rows)
    palette = {(int(c[0]) << 24) | (int(c[1]) << 16) | (int(c[2]) << 8) | 255
               for c in [*BASE_COLOURS, NO_MATCH]}  # fmt: skip
    for colours in column(rrd, "/world/scan", "Points3D:colors"):
        assert set(colours) <= palette and len(set(colours)) >= 2  # more than one base answers
