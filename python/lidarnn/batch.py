"""Many recordings' odometry on Ray: one task per recording, each the same run as ``lidarnn
odometry`` under one config, results written by the driver.

    from lidarnn import batch

    summary = batch.run(["drive1.pcap", "drive2.bag"], "results/", workers=2)
    print(summary["failed"], [r["status"] for r in summary["recordings"]])

Each input is a path every worker can read (a shared file system); the workers send their
results back through Ray's object store (a few files of text a recording), and the driver
writes each recording's folder under ``out_dir`` atomically (a temporary folder, then a
rename), so a killed run never leaves a half folder that looks complete and ``resume=True``
skips exactly the recordings already done. A recording that fails (an error, or its worker
killed) is run again up to ``retries`` times, then reported with its error; the others finish.
Without ``address`` a local Ray with ``workers`` CPUs is started and shut down; with one
(``"auto"``, ``"ray://HOST:PORT"``, a head's address) the run joins that cluster.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import re
import shutil
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Callable, Optional, Sequence

from . import _core

#: The files of a recording's results folder (issue F's names; <name> the recording's).
RESULT_SUFFIXES = (
    "_poses_tum.txt",
    "_poses_kitti.txt",
    "_poses.npy",
    "_stamps.txt",
    "_config.yaml",
    "_summary.json",
)
#: Ray's shared-memory object store of a local cluster, bytes: a recording's results are a few
#: MiB at most, so a small store keeps a laptop's /dev/shm free.
LOCAL_OBJECT_STORE_BYTES = 128 * 2**20
#: Seconds between a worker's progress reports (frames, share of its input read; the first at
#: its first frame): each is a message to a Ray actor, whose CPU time comes out of the workers'
#: on a small machine (at 0.1 s, 2 workers on 2 cores took about 1.4x as long).
REPORT_EVERY_S = 0.5
#: Seconds the driver waits for a result before it looks at the progress again (with
#: ``on_progress`` only).
POLL_S = 0.1


@dataclasses.dataclass
class Recording:
    """One input of a batch: its results name (unique in the batch), path and size."""

    name: str
    path: str
    size_bytes: int
    ground_truth: Optional[str] = None


class Error(_core.Error):
    """A batch that could not run at all (no input, a clash of names, no Ray)."""


def recordings(inputs: Sequence[str | os.PathLike], ground_truth=None) -> list[Recording]:
    """The batch's recordings in the order given, each named as ``lidarnn odometry --results``
    names it (the input's stem); names that clash take their parent folders' names in front
    ("car1_drive", "car2_drive") until they differ. ``ground_truth``: a folder of
    ``<name>.txt`` (TUM or KITTI) files; a recording without one has no error column."""
    from .evaluation import results_name

    # every worker reads the same path: a relative one would name another file on another node
    paths = [p if "://" in p else os.path.abspath(p) for p in map(os.fspath, inputs)]
    if not paths:
        raise Error("no input recordings")
    live = [p for p in paths if p.startswith("udp://")]
    if live:
        raise Error(f"{live[0]}: a live source never ends; lidarnn batch takes recordings")
    dup = sorted({p for p in paths if paths.count(p) > 1})
    if dup:
        raise Error(f"inputs given twice: {', '.join(dup)}")
    names = [results_name(p) for p in paths]
    depth = 0
    while len(set(names)) < len(names) and depth < 16:
        depth += 1
        names = [
            _prefixed(p, results_name(p), depth) if names.count(n) > 1 else n
            for p, n in zip(paths, names)
        ]
    if len(set(names)) < len(names):
        raise Error(f"inputs whose results names clash: {', '.join(paths)}")
    out = []
    for p, n in zip(paths, names):
        gt = None
        if ground_truth is not None:
            candidate = Path(ground_truth) / f"{n}.txt"
            gt = str(candidate) if candidate.is_file() else None
        out.append(Recording(n, p, _size_bytes(p), gt))
    return out


def _prefixed(path: str, name: str, depth: int) -> str:
    parents = Path(os.path.abspath(path.rstrip("/" + os.sep))).parent.parts[1:]
    kept = [re.sub(r"[^A-Za-z0-9._-]+", "_", x) for x in parents[-depth:]]
    return "_".join([*kept, name])


def _size_bytes(path: str) -> int:
    """A file's size, a folder's files' total (0 for what cannot be read here, a live URI)."""
    p = Path(path)
    try:
        if p.is_dir():
            return sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
        return p.stat().st_size
    except OSError:
        return 0


def _complete_summary(out_dir: Path, rec: Recording, config_sha: str) -> Optional[dict]:
    """The summary of ``out_dir/<name>/`` if it holds this recording's whole results under this
    config, else None."""
    d = out_dir / rec.name
    if not all((d / f"{rec.name}{s}").is_file() for s in RESULT_SUFFIXES):
        return None
    try:
        s = json.loads((d / f"{rec.name}_summary.json").read_text())
    except (OSError, ValueError):
        return None
    b = s.get("batch", {}) if isinstance(s, dict) else {}
    return s if b.get("input") == rec.path and b.get("config_sha256") == config_sha else None


# ---------------------------------------------------------------- the worker's side


def register_recording(rec: Recording, cfg, tracker=None, config_sha: Optional[str] = None) -> dict:
    """One recording's odometry, as ``lidarnn odometry`` runs it: {"row": the summary row,
    "files": {file name: bytes}} (the results folder's files). Raises what the run raises
    (lidarnn.Error for damaged or unreadable input, no frame registered)."""
    from . import evaluation
    from .cli.odometry import MAX_FLAGGED_FRACTION, open_input, register, summarize
    from ._console import console

    gt = evaluation.load_ground_truth(rec.ground_truth) if rec.ground_truth else None
    source, options = open_input(rec.path, cfg)
    report = _Reporter(rec.name, tracker, getattr(source, "progress", None))
    r = register(source, options, cfg, on_frame=report.frame)
    report.flush()
    if not r.results:
        raise _core.Error(
            f"no frame to register in {rec.path} ({r.frames_read} read, "
            f"{r.skipped_incomplete} incomplete)"
        )
    err, gt_error, tum = console(stderr=True), None, f"{rec.name}_poses_tum.txt"
    try:
        summary = summarize(rec.path, r, source, gt, err, trajectory=tum)
    except (ValueError, _core.Error) as e:  # the poses stand; the ground truth does not fit
        gt, gt_error = None, f"ground truth {rec.ground_truth} not used: {e}"
        summary = summarize(rec.path, r, source, None, err, trajectory=tum)
    summary["batch"] = {"input": rec.path, "config_sha256": config_sha or config_sha256(cfg)}
    flagged_most = summary["flagged"] > MAX_FLAGGED_FRACTION * summary["frames"]
    row = {
        "frames": summary["frames"],
        "flagged": summary["flagged"],
        "fps": summary["fps"],
        "wall_s": summary["wall_s"],
        "ate_m": summary.get("accuracy", {}).get("ate_m"),
        "status": "flagged" if flagged_most else "ok",
        "error": (
            f"{summary['flagged']} of {summary['frames']} frames flagged" if flagged_most else None
        ),
        "ground_truth_error": gt_error,
    }
    with tempfile.TemporaryDirectory(prefix="lidarnn-batch-") as tmp:
        evaluation.write_results(tmp, rec.name, r.stamps_ns, r.poses, r.config, summary, gt)
        files = {f.name: f.read_bytes() for f in Path(tmp).iterdir()}
    return {"row": row, "files": files}


class _Reporter:
    """A worker's progress to the driver's tracker: frames and share read, every REPORT_EVERY_S."""

    def __init__(self, name: str, tracker, fraction):
        self.name, self.tracker, self.fraction = name, tracker, fraction
        self.frames, self._last = 0, 0.0

    def frame(self, _frame=None) -> None:
        self.frames += 1
        now = time.monotonic()
        if self.tracker is not None and now - self._last >= REPORT_EVERY_S:
            self._last = now
            self.flush()

    def flush(self) -> None:
        if self.tracker is None:
            return
        f = self.fraction() if self.fraction is not None else None
        self.tracker.update.remote(self.name, os.getpid(), self.frames, f)


def config_sha256(cfg) -> str:
    """A config's fingerprint (its YAML): --resume keeps only results made under the same."""
    from .config import dump

    return hashlib.sha256(dump(cfg).encode()).hexdigest()


# ---------------------------------------------------------------- the driver's side


def run(
    inputs: Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    *,
    workers: Optional[int] = None,
    address: Optional[str] = None,
    config=None,
    retries: int = 1,
    resume: bool = False,
    ground_truth: Optional[str | os.PathLike] = None,
    on_progress: Optional[Callable[[dict], None]] = None,
) -> dict:
    """Runs every recording's odometry on Ray and returns the batch summary (also written to
    ``out_dir/summary.json``): a row per recording (status ok / flagged / failed / skipped,
    frames, flagged frames, fps, ate_m, attempts, error) and the totals.

    config: a RunConfig, a YAML file's path, a mapping of sections, or None (the defaults);
    odometry threads default to 1 per recording here (the recordings are the parallelism).
    workers: recordings at once (default: the cluster's CPUs over the threads of one).
    on_progress: called every POLL_S with the progress (``progress()``'s dict)."""
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    cfg = batch_config(config)
    recs = recordings(inputs, ground_truth)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sha = config_sha256(cfg)
    rows = {r.name: _row(r) for r in recs}
    todo = []
    for r in recs:
        done = _complete_summary(out, r, sha) if resume else None
        if done is not None:
            rows[r.name].update(_done_row(out, r, done), status="skipped")
        else:
            todo.append(r)
    t0, start_s = time.monotonic(), 0.0
    if todo:
        with _one_run(), _Cluster(address, workers, cfg.odometry.threads) as cluster:
            start_s = time.monotonic() - t0
            _Scheduler(cluster, todo, rows, out, cfg, sha, retries, on_progress).run()
    summary = _batch_summary(recs, rows, time.monotonic() - t0, start_s, workers, address)
    summary["resume"] = resume
    _write_atomic(out / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    return summary


_ONE_RUN = threading.Lock()


@contextlib.contextmanager
def _one_run():
    """One batch at a time in a process: Ray has one driver a process."""
    if not _ONE_RUN.acquire(blocking=False):
        raise Error(
            "lidarnn.batch.run is already running in this process (one Ray driver a process: "
            "give one call every recording)"
        )
    try:
        yield
    finally:
        _ONE_RUN.release()


def batch_config(config):
    """The batch's RunConfig: ``config`` as given, one odometry thread unless it says more."""
    from . import config as cfgmod

    if config is None:
        cfg = cfgmod.RunConfig()
    elif isinstance(config, cfgmod.RunConfig):
        cfg = config
    elif isinstance(config, dict):
        cfg = cfgmod.from_dict(config)
    else:
        cfg = cfgmod.load(config)
    if "odometry.threads" not in cfg.given:
        cfg = dataclasses.replace(cfg, odometry=dataclasses.replace(cfg.odometry, threads=1))
    return cfg


def _row(rec: Recording) -> dict:
    return {
        "name": rec.name,
        "input": rec.path,
        "status": "pending",
        "frames": None,
        "flagged": None,
        "fps": None,
        "wall_s": None,
        "ate_m": None,
        "attempts": 0,
        "error": None,
        "attempt_errors": [],
        "ground_truth_error": None,
        "results": None,
    }


def _done_row(out: Path, rec: Recording, s: dict) -> dict:
    """A complete results folder's row, from its summary ``s``."""
    return {
        "frames": s.get("frames"),
        "flagged": s.get("flagged"),
        "fps": s.get("fps"),
        "wall_s": s.get("wall_s"),
        "ate_m": (s.get("accuracy") or {}).get("ate_m"),
        "results": str(out / rec.name),
    }


class _Cluster:
    """Ray for the batch: a local instance with ``workers`` x ``threads`` CPUs (shut down at
    the end) or the cluster at ``address`` (only disconnected from)."""

    def __init__(self, address: Optional[str], workers: Optional[int], threads: int):
        self.address, self.workers, self.threads = address, workers, max(1, threads)

    def __enter__(self) -> "_Cluster":
        import logging

        try:
            import ray
        except ImportError:
            raise Error(
                "lidarnn batch needs Ray: pip install 'lidarnn[batch]' (or pip install ray)"
            ) from None
        self.ray = ray
        self.owned = not ray.is_initialized()  # a Ray the caller started is left running
        opts = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
        if self.owned and self.address is None:
            n = self.workers or os.cpu_count() or 1
            ray.init(
                num_cpus=n * self.threads, object_store_memory=LOCAL_OBJECT_STORE_BYTES, **opts
            )
        elif self.owned:
            del opts["include_dashboard"]
            ray.init(address=self.address, **opts)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = self.workers or max(1, cpus // self.threads)
        # Where Ray's CPUs cap the recordings at once (its own local instance, or a cluster
        # without --workers), one more a slot waits queued in Ray, so that a worker starts its
        # next recording while the driver writes the last one's results; --workers on a
        # cluster of more CPUs is kept exactly.
        capped = self.owned and self.address is None or self.workers is None
        self.in_flight = 2 * self.slots if capped else self.slots
        return self

    def __exit__(self, *exc) -> None:
        if self.owned:
            self.ray.shutdown()


class _Scheduler:
    """Keeps the cluster's ``in_flight`` recordings submitted, retries the failed, writes each
    result as it comes."""

    def __init__(self, cluster: _Cluster, todo, rows, out: Path, cfg, sha, retries, on_progress):
        import ray

        self.ray, self.cluster = ray, cluster
        self.queue = list(todo)
        self.rows, self.out, self.cfg, self.sha, self.retries = rows, out, cfg, sha, retries
        self.on_progress = on_progress
        self.by_name = {r.name: r for r in todo}
        self.tracker = ray.remote(num_cpus=0)(_Tracker).remote()
        self.task = ray.remote(_task).options(
            num_cpus=cluster.threads, max_retries=0, retry_exceptions=False
        )
        self.running: dict = {}  # object ref -> recording
        self.t0 = time.monotonic()
        self.total_bytes = sum(r.size_bytes for r in todo) or 1
        self.done_bytes = 0
        self._live: dict = {}

    def run(self) -> None:
        while self.queue or self.running:
            while self.queue and len(self.running) < self.cluster.in_flight:
                self._submit(self.queue.pop(0))
            ready, _ = self.ray.wait(list(self.running), num_returns=1, timeout=POLL_S)
            for ref in ready:
                self._finish(ref, self.running.pop(ref))
            if self.on_progress is not None:
                self.on_progress(self.progress())

    def _submit(self, rec: Recording) -> None:
        row = self.rows[rec.name]
        row["attempts"] += 1
        row["status"] = "running"
        self.running[self.task.remote(rec, self.cfg, self.tracker, self.sha)] = rec

    def _finish(self, ref, rec: Recording) -> None:
        row = self.rows[rec.name]
        try:
            result = self.ray.get(ref)
        except Exception as e:  # the task's own error, or its worker's death
            row["error"] = _error_line(e)
            row["attempt_errors"].append(row["error"])
            if row["attempts"] <= self.retries:
                row["status"] = "retrying"
                self.queue.insert(0, rec)
            else:
                row["status"] = "failed"
                self.done_bytes += rec.size_bytes
            return
        _write_results(self.out, rec.name, result["files"])
        row.update(result["row"], results=str(self.out / rec.name))  # its error too (None: ok)
        self.done_bytes += rec.size_bytes

    def progress(self) -> dict:
        """Recordings done / running / failed, frames and frames per second over the cluster,
        the share of the batch's input read and the seconds left (None until known)."""
        live = self._live
        try:
            live = self._live = self.ray.get(self.tracker.snapshot.remote(), timeout=5)
        except self.ray.exceptions.RayError:  # the tracker lost or slow: its last answer
            pass
        names = {r.name for r in self.running.values()}
        running = {k: v for k, v in live.items() if k in names}
        frames = sum(v["frames"] for v in live.values())
        read = self.done_bytes + sum(
            (v["fraction"] or 0.0) * self.by_name[k].size_bytes for k, v in running.items()
        )
        share = min(1.0, read / self.total_bytes)
        elapsed = time.monotonic() - self.t0
        statuses = [r["status"] for r in self.rows.values()]
        return {
            "done": sum(s in ("ok", "flagged") for s in statuses),
            "running": min(len(self.running), self.cluster.slots),
            "failed": statuses.count("failed"),
            "skipped": statuses.count("skipped"),
            "total": len(self.rows),
            "frames": frames,
            "fps": frames / elapsed if elapsed > 0 else 0.0,
            "share": share,
            "eta_s": elapsed * (1 - share) / share if share > 0.01 else None,
            "workers": {k: {"pid": v["pid"], "frames": v["frames"]} for k, v in running.items()},
        }


class _Tracker:
    """The driver's view of the running recordings (a Ray actor the workers report to)."""

    def __init__(self):
        self.live: dict = {}

    def update(self, name: str, pid: int, frames: int, fraction) -> None:
        self.live[name] = {"pid": pid, "frames": frames, "fraction": fraction}

    def snapshot(self) -> dict:
        return dict(self.live)


def _task(rec: Recording, cfg, tracker, config_sha: str) -> dict:
    """The Ray task: one recording (a module-level function, so workers import it by name)."""
    return register_recording(rec, cfg, tracker, config_sha)


def _error_line(e: BaseException) -> str:
    """A failure in one line: the task's own exception, or what became of its worker."""
    cause = getattr(e, "cause", None)
    if isinstance(cause, BaseException):
        e = cause
    text = " ".join(str(e).split()) or type(e).__name__
    if type(e).__module__.startswith("ray"):
        return f"{type(e).__name__}: {text[:300]}"
    return text[:500]


def _write_results(out: Path, name: str, files: dict) -> None:
    """A recording's folder, atomically: written beside under a temporary name, then renamed
    over any earlier one (which is moved aside first: a folder cannot be renamed onto another)."""
    final, token = out / name, uuid.uuid4().hex
    tmp = out / f".{name}.partial-{token}"
    tmp.mkdir()  # mkdir, not mkdtemp: the umask's mode, not 0700, as any folder the user makes
    for fname, data in files.items():
        (tmp / fname).write_bytes(data)
    old = out / f".{name}.old-{token}" if final.exists() else None
    if old is not None:
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _batch_summary(recs, rows, wall_s, start_s, workers, address) -> dict:
    """The batch's summary: every row in the inputs' order and the totals; the rates count the
    time after Ray started (``ray_start_s``: starting or joining it)."""
    ordered = [rows[r.name] for r in recs]
    ran = [r for r in ordered if r["status"] in ("ok", "flagged")]
    frames = sum(r["frames"] or 0 for r in ran)
    run_s = wall_s - start_s
    return {
        "recordings": ordered,
        "total": len(ordered),
        "ok": sum(r["status"] == "ok" for r in ordered),
        "flagged": [r["name"] for r in ordered if r["status"] == "flagged"],
        "failed": [r["name"] for r in ordered if r["status"] == "failed"],
        "skipped": [r["name"] for r in ordered if r["status"] == "skipped"],
        "frames": frames,
        "wall_s": wall_s,
        "ray_start_s": start_s,
        "frames_per_s": frames / run_s if run_s > 0 else 0.0,
        "recordings_per_min": 60 * len(ran) / run_s if run_s > 0 else 0.0,
        "workers": workers,
        "address": address,
    }
