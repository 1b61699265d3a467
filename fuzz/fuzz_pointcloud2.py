#!/usr/bin/env python3
"""atheris (libFuzzer for Python) target: one ROS 2 sensor_msgs/msg/PointCloud2 message as a bag
stores it (CDR bytes), deserialized with rosbags' Humble typestore, decoded by
lidarnn.pointcloud2.decode_pointcloud2, then put on a sequence grid (sequence.fit_grid and
sequence.project, as lidarnn.open does with a PointCloud2 bag's clouds).

A message that does not deserialize must raise one of the errors the bag reader counts
(lidarnn.bag._serde_errors); one that does not decode, fit or project, lidarnn.Error (a
ValueError). A frame must account for every point: placed + invalid + dropped = points in; no
float becomes an integer it does not fit (numpy's "invalid value encountered in cast" is an
error here).

    python fuzz/fuzz_pointcloud2.py build/fuzz/seeds/fuzz_pointcloud2 -runs=1000 -max_len=65536
"""

import warnings

import atheris
import atheris_main
import numpy  # noqa: F401 - imported first so that only the decoding and the grid are instrumented

with atheris.instrument_imports(include=["lidarnn", "rosbags.serde"]):
    from lidarnn import pointcloud2, sequence
    from lidarnn.bag import _serde_errors
    import rosbags.serde  # noqa: F401 - the CDR deserializer the bag reader uses

# a float cast to an integer type that cannot hold it (NaN, inf, out of range) makes garbage
# numbers silently (numpy only warns): a finding in the modules under test, as an exception
# would be (their float-to-float casts, where a signalling NaN warns the same, are quieted)
warnings.filterwarnings(
    "error", "invalid value encountered in cast", RuntimeWarning, r"lidarnn\.(sequence|pointcloud2)"
)

TYPESTORE = pointcloud2._humble()
SERDE_ERRORS = _serde_errors()
PERIOD_NS = 100_000_000


def check_frame(frame, cloud) -> None:
    """The frame's counters add up and its valid cells hold finite points."""
    if frame.meta["points_in"] != len(cloud.xyz):
        raise AssertionError(f"points_in {frame.meta['points_in']} of a cloud of {len(cloud.xyz)}")
    atheris_main.check_frame_counters(frame)


def one(data: bytes) -> None:
    try:
        msg = TYPESTORE.deserialize_cdr(data, pointcloud2.POINTCLOUD2)
    except SERDE_ERRORS:
        return
    try:
        cloud = pointcloud2.decode_pointcloud2(msg)
        grid = sequence.fit_grid([cloud])
        frame = sequence.project(cloud, grid, 0, PERIOD_NS)
    except ValueError:  # lidarnn.Error is one
        return
    check_frame(frame, cloud)


if __name__ == "__main__":
    atheris_main.main(one)
