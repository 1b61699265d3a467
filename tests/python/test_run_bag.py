"""An odometry run as ROS 2 messages (lidarnn.run_bag, `lidarnn odometry --mcap`): read back with
the mcap library and rosbags' deserializer, every frame's cloud, pose, transform and NN
correspondences are there and agree with the run."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import lidarnn
from lidarnn import evaluation


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    from lidarnn.sim import simulate

    d = tmp_path_factory.mktemp("runbag")
    simulate(d / "d.pcap", frames=5, seed=6, speed_mps=8.0, yaw_rate_dps=10.0)
    return d / "d.pcap"


def messages(path):
    """{topic: [(log_time, message)]} of an MCAP file, deserialized with rosbags."""
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    out: dict = {}
    with open(path, "rb") as fh:
        for schema, channel, m in make_reader(fh).iter_messages():
            out.setdefault(channel.topic, []).append(
                (m.log_time, ts.deserialize_cdr(m.data, schema.name))
            )
    return out


def test_quaternion_of_rotations():
    from lidarnn.run_bag import quaternion_xyzw

    rng = np.random.default_rng(5)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        x, y, z, w = q
        R = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])  # fmt: skip
        np.testing.assert_allclose(quaternion_xyzw(R), q if w >= 0 else -q, atol=1e-12)


def test_odometry_run_as_mcap(drive, tmp_path):
    out = tmp_path / "run.mcap"
    tum = tmp_path / "t.tum"
    r = subprocess.run(
        [sys.executable, "-m", "lidarnn", "odometry", str(drive), "-o", str(tum), "--mcap",
         str(out), "--frame-id", "rslidar"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    stamps, poses = evaluation.read_tum(tum)
    msgs = messages(out)
    assert sorted(msgs) == ["/nn", "/odom", "/points", "/tf"]
    assert [t for t, _ in msgs["/odom"]] == list(stamps)
    frames = [f for f in lidarnn.open(drive) if f.complete]
    for (t, odom), (_, tf), T in zip(msgs["/odom"], msgs["/tf"], poses):
        assert odom.header.frame_id == "world" and odom.child_frame_id == "rslidar"
        p = odom.pose.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], T[:3, 3], atol=1e-9)
        tr = tf.transforms[0]
        assert (
            tr.child_frame_id == "rslidar"
            and tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec == t
        )
    # the first frame: the world, no match; the others: their queries and answers
    assert len(msgs["/points"]) == len(frames) and len(msgs["/nn"]) == len(frames) - 1
    for _, cloud in msgs["/points"]:
        assert cloud.header.frame_id == "rslidar" and cloud.height == frames[0].rings
    for _, nn in msgs["/nn"]:
        names = [f.name for f in nn.fields]
        assert names == ["x", "y", "z", "dist_m", "base", "computations"]
        pts = np.frombuffer(nn.data.tobytes(), np.dtype({
            "names": names, "formats": ["<f4", "<f4", "<f4", "<f4", "<i2", "<u4"],
            "offsets": [0, 4, 8, 12, 16, 18], "itemsize": nn.point_step,
        }))  # fmt: skip
        found = pts["base"] >= 0
        assert found.mean() > 0.8 and np.all(pts["dist_m"][found] <= 4.0)
        assert np.isnan(pts["dist_m"][~found]).all() and (pts["computations"][found] > 0).all()
