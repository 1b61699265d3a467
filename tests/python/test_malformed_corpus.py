"""Issue E: the malformed-capture corpus generated from the real captures (malformed.py). Every
variant runs through `lidarnn info --json` in a child process: it must end with its documented
exit code (0, or 2 for what is not a capture), never by a signal, and keep every frame the
damage did not touch; damage that is counted must show in its counter."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import lidarnn
from conftest import real_file
from malformed import CAPTURES, read_records, to_pcap, variants

DRIVER = r"""
import contextlib, io, json, sys
from lidarnn.cli import main
for path in sys.argv[1:]:
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        code = main(["info", path, "--json"])
    info = json.loads(buf.getvalue()) if code == 0 else {}
    print(json.dumps({"path": path, "code": code, "frames": info.get("frames", 0),
                      "warnings": info.get("warnings", {}), "malformed": info.get("malformed", 0),
                      "foreign": info.get("foreign", 0), "truncation": info.get("truncation"),
                      "stderr": err.getvalue()[-300:]}))
"""


def _capture(rel: str) -> Path:
    p = real_file(rel)
    return next(iter(sorted(p.glob("*.pcap")))) if p.is_dir() else p


@pytest.mark.parametrize("rel", CAPTURES)
def test_every_variant_ends_cleanly_and_keeps_the_good_frames(rel, tmp_path):
    path = _capture(rel)
    cut = tmp_path / "intact.pcap"  # the variants start from the first records of the capture
    cut.write_bytes(to_pcap(*read_records(path)))
    intact = lidarnn.info(cut)["frames"]
    vs = list(variants(path, intact))
    files = []
    for v in vs:
        f = tmp_path / f"{v.name}.pcap"
        f.write_bytes(v.data)
        files.append(str(f))
    proc = subprocess.run(
        [sys.executable, "-c", DRIVER, *files], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, f"driver ended by {proc.returncode}: {proc.stderr[-2000:]}"
    results = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(results) == len(vs)
    for v, r in zip(vs, results):
        assert r["code"] == v.exit_code, (v.name, r)
        if v.exit_code:
            assert "error" in r["stderr"], (v.name, r)  # a clear message on stderr
            continue
        assert r["frames"] >= v.min_frames, (v.name, r["frames"], v.min_frames)
        if v.counter:
            assert r[v.counter] or r["warnings"].get(v.counter, 0) > 0, (v.name, r)
    by = {v.name: r for v, r in zip(vs, results)}
    assert by["foreign-traffic"]["foreign"] > 0 if "foreign-traffic" in by else True
