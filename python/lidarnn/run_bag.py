"""An odometry run as ROS 2 messages, for Foxglove or RViz (``ros2 bag play``) to replay:
``lidarnn odometry ... --mcap run.mcap``.

Per registered frame, at its stamp:

- ``/points`` (sensor_msgs/msg/PointCloud2, frame ``sensor``): the frame as matched (deskewed),
  organized, in velodyne_pointcloud's fields (:func:`lidarnn.pointcloud2.frame_message`);
- ``/odom`` (nav_msgs/msg/Odometry, ``world`` -> ``sensor``): its pose;
- ``/tf`` (tf2_msgs/msg/TFMessage): the same transform, so a viewer places ``/points``;
- ``/nn`` (PointCloud2, frame ``world``): the final match's queries, with ``dist_m`` (float32,
  the neighbour's distance, NaN: none), ``base`` (int16, which base frame answered, -1: none)
  and ``computations`` (uint32, the query's distance computations): the NN correspondences.

Written as it runs (one frame in memory), with rosbags' writer; a ``.mcap`` path is one MCAP
file, any other a bag folder (``storage`` sqlite3 or mcap).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Optional

import numpy as np

from ._core import Error
from .pointcloud2 import FLOAT32, INT16, UINT32, _humble, _writer_options, frame_message
from .trajectory import _quat_from_R

WORLD = "world"
TOPICS = ("/points", "/odom", "/tf", "/nn")
_NN_FIELDS = [("x", FLOAT32, 0), ("y", FLOAT32, 4), ("z", FLOAT32, 8), ("dist_m", FLOAT32, 12),
              ("base", INT16, 16), ("computations", UINT32, 18)]  # fmt: skip
_NN_STEP = 22


def _stamp(ts, stamp_ns: int):
    return ts.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (the TUM writer's)."""
    q = _quat_from_R(np.asarray(R, dtype=np.float64))
    return q if q[3] >= 0 else -q


class RunBag:
    """Writes a run's messages as frames come (``add``), finished by ``close`` (a context
    manager too). ``sensor_frame``: the frame_id of the sensor's messages."""

    def __init__(self, path: str | os.PathLike, storage: str = "mcap", sensor_frame="sensor"):
        from rosbags.rosbag2 import Writer

        self.path = Path(path)
        self.sensor_frame = sensor_frame
        self.frames = 0
        self._ts = _humble()
        self._lone = self.path.suffix.lower() == ".mcap"
        if self.path.exists():
            raise Error(f"cannot write '{self.path}': it exists")
        self._tmp = None
        folder = self.path
        if self._lone:  # rosbags writes a folder: the file is moved out of it at close
            self._tmp = tempfile.TemporaryDirectory(
                dir=self.path.parent, prefix=f".{self.path.name}."
            )
            folder = Path(self._tmp.name) / "bag"
        try:
            kw = _writer_options("mcap" if self._lone else storage, Writer)
            self._w = Writer(folder, **kw)
            self._w.open()
        except Error:
            raise
        except Exception as e:  # rosbags' WriterError and the like: one line
            raise Error(f"cannot write '{self.path}': {e}") from None
        self._folder = folder
        types = ("sensor_msgs/msg/PointCloud2", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage",
                 "sensor_msgs/msg/PointCloud2")  # fmt: skip
        self._conns = {
            t: self._w.add_connection(t, m, typestore=self._ts) for t, m in zip(TOPICS, types)
        }

    def _write(self, topic: str, stamp_ns: int, msg) -> None:
        self._w.write(self._conns[topic], stamp_ns, self._ts.serialize_cdr(msg, msg.__msgtype__))

    def add(self, frame, result) -> None:
        """One registered frame and its result (with the query details of
        ``Odometry.keep_query_details``; without them only its pose is written)."""
        stamp = int(result.stamp_ns)
        T = np.asarray(result.T_world_sensor, dtype=np.float64)
        if result.deskewed_xyz_m is not None:
            xyz = result.deskewed_xyz_m.reshape(frame.xyz.shape)
            matched = replace(frame, xyz=xyz.astype(np.float32))
            self._write("/points", stamp, frame_message(matched, self.sensor_frame))
        self._write_pose(stamp, T)
        if result.query_xyz_m is not None:
            self._write("/nn", stamp, self._nn_message(stamp, T, result))
        self.frames += 1

    def _write_pose(self, stamp_ns: int, T: np.ndarray) -> None:
        ts = self._ts
        t = ts.types
        header = t["std_msgs/msg/Header"](stamp=_stamp(ts, stamp_ns), frame_id=WORLD)
        q = quaternion_xyzw(T[:3, :3])
        pos = t["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3])
        rot = t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
        cov = np.zeros(36)  # not estimated
        pose = t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](position=pos, orientation=rot), covariance=cov
        )
        vec = t["geometry_msgs/msg/Vector3"]
        twist = t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](
                linear=vec(x=0, y=0, z=0), angular=vec(x=0, y=0, z=0)
            ),
            covariance=np.full(36, -1.0),  # unknown, as REP 105 marks it
        )
        odom = t["nav_msgs/msg/Odometry"](
            header=header, child_frame_id=self.sensor_frame, pose=pose, twist=twist
        )
        self._write("/odom", stamp_ns, odom)
        transform = t["geometry_msgs/msg/TransformStamped"](
            header=header,
            child_frame_id=self.sensor_frame,
            transform=t["geometry_msgs/msg/Transform"](
                translation=vec(x=T[0, 3], y=T[1, 3], z=T[2, 3]), rotation=rot
            ),
        )
        self._write("/tf", stamp_ns, t["tf2_msgs/msg/TFMessage"](transforms=[transform]))

    def _nn_message(self, stamp_ns: int, T: np.ndarray, result):
        from .pointcloud2 import _DATATYPES

        q = np.asarray(result.query_xyz_m, dtype=np.float64)
        world = q @ T[:3, :3].T + T[:3, 3]
        n = len(world)
        dtype = np.dtype(
            {
                "names": [f[0] for f in _NN_FIELDS],
                "formats": ["<" + _DATATYPES[f[1]] for f in _NN_FIELDS],
                "offsets": [f[2] for f in _NN_FIELDS],
                "itemsize": _NN_STEP,
            }
        )
        pts = np.zeros(n, dtype)
        for a, name in enumerate("xyz"):
            pts[name] = world[:, a]
        pts["dist_m"] = result.query_dist_m
        pts["base"] = result.query_base
        pts["computations"] = np.minimum(result.query_computations, np.iinfo(np.uint32).max)
        t = self._ts.types
        return t["sensor_msgs/msg/PointCloud2"](
            header=t["std_msgs/msg/Header"](stamp=_stamp(self._ts, stamp_ns), frame_id=WORLD),
            height=1,
            width=n,
            fields=[
                t["sensor_msgs/msg/PointField"](name=nm, offset=off, datatype=dt, count=1)
                for nm, dt, off in _NN_FIELDS
            ],
            is_bigendian=False,
            point_step=_NN_STEP,
            row_step=_NN_STEP * n,
            data=pts.view(np.uint8).reshape(-1),
            is_dense=True,
        )

    def close(self) -> Optional[Path]:
        """Finishes the bag (for a .mcap path: moves the file into place); the path written."""
        if self._w is None:
            return None
        self._w.close()
        self._w = None
        if self._lone:
            (mcap,) = self._folder.glob("*.mcap")
            shutil.move(mcap, self.path)
            self._tmp.cleanup()
        return self.path

    def __enter__(self) -> "RunBag":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
