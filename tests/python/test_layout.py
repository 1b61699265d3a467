"""The package by concern: the names callers import still import from where they did, and are
the same objects as in their new modules."""

from __future__ import annotations

import subprocess
import sys

import pytest

import lidarnn


@pytest.mark.parametrize(
    "module, names",
    [
        (
            "formats",
            "pcd:read_pcd pcd:write_pcd pcd:_lzf_decompress ply:read_ply ply:write_ply "
            "kitti:read_kitti_bin kitti:write_kitti_bin npz:read_frame_npz npz:read_archive "
            "npz:write_archive npz:_frame_arrays points:read_points points:write_frame "
            "points:frame_to_fields points:grid_comment_of points:read_grid_comment "
            "_common:MAX_ARRAY_BYTES",
        ),
        (
            "bench",
            "frontend:run frontend:print_table frontend:bench_convert frontend:bench_decode "
            "results:machine results:write_json",
        ),
        (
            "evaluation",
            "trajectory:read_tum trajectory:read_kitti_poses trajectory:read_kitti_calib "
            "trajectory:read_trajectory trajectory:write_trajectory trajectory:load_ground_truth "
            "trajectory:kitti_camera_to_lidar metrics:umeyama_rigid metrics:ape_translation "
            "metrics:rpe metrics:segment_errors metrics:kitti_metrics metrics:path_lengths_m "
            "metrics:KITTI_LENGTHS_M",
        ),
        ("pipeline", "plot:plot"),
    ],
)
def test_old_names_are_the_new_objects(module, names):
    import importlib

    old = importlib.import_module(f"lidarnn.{module}")
    for entry in names.split():
        where, name = entry.split(":")
        new = importlib.import_module(
            f"lidarnn.{module}.{where}" if module in ("formats", "bench") else f"lidarnn.{where}"
        )
        assert getattr(old, name) is getattr(new, name), (module, entry)


def test_bench_nn_is_the_bench_package_module():
    from lidarnn import bench_nn
    from lidarnn.bench import nn

    assert bench_nn is nn and callable(bench_nn.icp_measured)


def test_free_port_offset_is_a_test_helper():
    assert not hasattr(lidarnn.io, "free_port_offset")
    from ports import free_port_offset

    off = free_port_offset(3)
    assert 20000 <= off < 40000


def test_matplotlib_is_imported_only_to_plot():
    code = "import sys, lidarnn.pipeline, lidarnn.evaluation; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
