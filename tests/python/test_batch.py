"""lidarnn.batch and ``lidarnn batch`` on a local Ray: the same trajectories as ``lidarnn
odometry``, a corrupt recording reported while the others finish, a worker killed mid-recording
retried, --resume finishing only what an interrupted run left."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="lidarnn batch needs Ray (pip install '.[batch]')")

from lidarnn import batch  # noqa: E402
from lidarnn.sim import simulate, simulate_sequence  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module's in-process runs (batch.run joins it, leaves it running)."""
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        object_store_memory=batch.LOCAL_OBJECT_STORE_BYTES,
    )
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Three simulated recordings (two RS-16 pcaps, a KITTI folder) with their ground truth in
    gt/<name>.txt, a long pcap for the kill test and a corrupt pcap."""
    d = tmp_path_factory.mktemp("batch")
    gt = d / "gt"
    gt.mkdir()
    simulate(d / "street.pcap", frames=8, seed=3, speed_mps=8.0, tum_path=gt / "street.txt")
    simulate(
        d / "turn.pcap",
        frames=8,
        seed=4,
        speed_mps=4.0,
        yaw_rate_dps=30.0,
        tum_path=gt / "turn.txt",
    )
    simulate_sequence(d / "kitti", beams="vlp16", frames=6, seed=5)
    (gt / "kitti.txt").write_bytes((d / "kitti" / "poses.txt").read_bytes())  # KITTI: by index
    simulate(d / "long.pcap", frames=150, seed=6, speed_mps=6.0)
    corrupt = d / "broken.pcap"
    corrupt.write_bytes(b"\xd4\xc3\xb2\xa1" + os.urandom(3000))
    return d


def odometry_tum(path: Path, out: Path, *extra) -> bytes:
    """The trajectory ``lidarnn odometry`` writes for one recording."""
    r = subprocess.run(
        [sys.executable, "-m", "lidarnn", "odometry", str(path), "-o", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    return out.read_bytes()


def test_batch_gives_odometry_trajectories_and_names_the_corrupt_file(
    local_ray, recordings, tmp_path
):
    d = recordings
    inputs = [d / "street.pcap", d / "broken.pcap", d / "turn.pcap", d / "kitti"]
    s = batch.run(inputs, tmp_path / "out", workers=2, ground_truth=d / "gt")
    rows = {r["name"]: r for r in s["recordings"]}
    assert [r["name"] for r in s["recordings"]] == ["street", "broken", "turn", "kitti"]
    assert s["failed"] == ["broken"] and s["ok"] == 3
    assert rows["broken"]["attempts"] == 2  # retried once, as --retries 1 says
    assert "broken.pcap" in rows["broken"]["error"]
    assert not (tmp_path / "out" / "broken").exists()
    for name in ("street", "turn", "kitti"):
        row = rows[name]
        assert row["status"] == "ok" and row["frames"] >= 5 and row["attempts"] == 1
        assert row["ate_m"] is not None and row["ate_m"] < 0.05
        folder = tmp_path / "out" / name
        for suffix in batch.RESULT_SUFFIXES:
            assert (folder / f"{name}{suffix}").is_file()
        src = d / ("kitti" if name == "kitti" else f"{name}.pcap")
        expect = odometry_tum(src, tmp_path / f"{name}.tum")
        assert (folder / f"{name}_poses_tum.txt").read_bytes() == expect
        summary = json.loads((folder / f"{name}_summary.json").read_text())
        assert summary["frames"] == row["frames"] and summary["batch"]["input"] == str(src)
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_disk["failed"] == ["broken"] and len(on_disk["recordings"]) == 4
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


def test_a_worker_killed_mid_recording_is_retried(local_ray, recordings, tmp_path):
    d = recordings
    killed = {}

    def kill_once(p):
        w = p["workers"].get("long")
        if not killed and w is not None and w["frames"] >= 1:
            killed["pid"], killed["frames"] = w["pid"], w["frames"]
            os.kill(w["pid"], signal.SIGKILL)

    s = batch.run([d / "long.pcap"], tmp_path / "out", on_progress=kill_once)
    row = s["recordings"][0]
    assert killed, "the recording ended before the test could kill its worker"
    assert row["status"] == "ok" and row["attempts"] == 2, row
    assert "Worker" in row["attempt_errors"][0] or "died" in row["attempt_errors"][0]
    got = (tmp_path / "out" / "long" / "long_poses_tum.txt").read_bytes()
    assert got == odometry_tum(d / "long.pcap", tmp_path / "long.tum")


def test_resume_skips_complete_results_and_reruns_the_rest(local_ray, recordings, tmp_path):
    d, out = recordings, tmp_path / "out"
    inputs = [d / "street.pcap", d / "turn.pcap", d / "kitti"]
    first = batch.run(inputs[:2], out)
    assert first["ok"] == 2
    street_tum = (out / "street" / "street_poses_tum.txt").read_bytes()
    (out / "turn" / "turn_stamps.txt").unlink()  # an incomplete folder is run again
    (out / ".kitti.partial-x").mkdir()  # what a driver killed while writing leaves
    s = batch.run(inputs, out, resume=True)
    status = {r["name"]: (r["status"], r["attempts"]) for r in s["recordings"]}
    assert status == {"street": ("skipped", 0), "turn": ("ok", 1), "kitti": ("ok", 1)}
    assert s["skipped"] == ["street"] and s["frames"] > 0
    assert (out / "street" / "street_poses_tum.txt").read_bytes() == street_tum
    assert (out / "turn" / "turn_stamps.txt").is_file()
    # another config is another run: nothing is skipped
    again = batch.run(inputs[:1], out, resume=True, config={"odometry": {"voxel_m": 0.7}})
    assert again["recordings"][0]["status"] == "ok"


def test_ground_truth_that_does_not_fit_keeps_the_poses(local_ray, recordings, tmp_path):
    gt = tmp_path / "gt"
    gt.mkdir()
    # TUM poses an hour after the recording's stamps: no pose of it can be paired
    (gt / "kitti.txt").write_text("".join(f"{3600 + i} 0 0 0 0 0 0 1\n" for i in range(6)))
    s = batch.run([recordings / "kitti"], tmp_path / "out", ground_truth=gt)
    row = s["recordings"][0]
    assert row["status"] == "ok" and row["ate_m"] is None and row["attempts"] == 1
    assert "ground truth" in row["ground_truth_error"] and "not used" in row["ground_truth_error"]
    assert (tmp_path / "out" / "kitti" / "kitti_poses_tum.txt").is_file()


def test_one_run_at_a_time_in_a_process(local_ray, recordings, tmp_path):
    started, errors = threading.Event(), []

    def wait_in_progress(p):
        started.set()
        time.sleep(0.3)

    t = threading.Thread(
        target=batch.run,
        args=([recordings / "street.pcap"], tmp_path / "a"),
        kwargs={"on_progress": wait_in_progress},
    )
    t.start()
    assert started.wait(60)
    try:
        batch.run([recordings / "turn.pcap"], tmp_path / "b")
    except batch.Error as e:
        errors.append(str(e))
    t.join(120)
    assert errors and "already running" in errors[0]
    assert (tmp_path / "a" / "street" / "street_poses_tum.txt").is_file()


def test_live_sources_are_refused():
    with pytest.raises(batch.Error, match="never ends"):
        batch.recordings(["udp://0.0.0.0:6699"])


def test_without_ray_the_cli_says_what_to_install(recordings, tmp_path):
    code = (
        "import sys; sys.modules['ray'] = None; from lidarnn.cli import main; "
        f"sys.exit(main(['batch', {str(recordings / 'street.pcap')!r}, '-o', {str(tmp_path)!r}]))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "needs Ray" in r.stderr and "pip install" in r.stderr


def test_names_that_clash_take_their_folders(tmp_path):
    for car in ("car1", "car2"):
        (tmp_path / car).mkdir()
        (tmp_path / car / "drive.pcap").write_bytes(b"")
    recs = batch.recordings([tmp_path / "car1" / "drive.pcap", tmp_path / "car2" / "drive.pcap"])
    assert [r.name for r in recs] == ["car1_drive", "car2_drive"]
    with pytest.raises(batch.Error, match="given twice"):
        batch.recordings([tmp_path / "car1" / "drive.pcap"] * 2)
    with pytest.raises(batch.Error, match="no input"):
        batch.recordings([])


def run_cli(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "lidarnn", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )


def test_cli_exit_2_names_the_failed_recording(recordings, tmp_path):
    d = recordings
    r = run_cli(
        "batch", d / "street.pcap", d / "broken.pcap", "-o", tmp_path / "out", "--workers", "2"
    )
    assert r.returncode == 2, r.stderr
    assert "1 of 2 recordings failed" in r.stderr and "broken" in r.stderr
    assert "street" in r.stdout and "failed" in r.stdout
    assert (tmp_path / "out" / "street" / "street_poses_tum.txt").is_file()


def test_cli_interrupted_run_resumes_with_the_rest(recordings, tmp_path):
    """Ctrl-C after the first recording: exit 130, its folder complete; --resume runs the rest."""
    d, out = recordings, tmp_path / "out"
    args = [d / "street.pcap", d / "long.pcap", d / "turn.pcap", "-o", out, "--workers", "1"]
    env = dict(os.environ)
    p = subprocess.Popen(
        [sys.executable, "-m", "lidarnn", "batch", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 240
    while not (out / "street").exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert (out / "street" / "street_summary.json").is_file()
    assert not (out / "turn").exists()
    r = run_cli("batch", *args, "--resume", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["skipped"] == ["street"] and s["ok"] == 2
