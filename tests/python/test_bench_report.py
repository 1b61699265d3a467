"""BENCHMARK.md is what bench/report.py makes of the committed bench/results/*.json, and every
relative link of the documents resolves."""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "bench" / "results"


def _report():
    spec = importlib.util.spec_from_file_location("bench_report", ROOT / "bench" / "report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_md_is_generated_from_the_results():
    text = (ROOT / "BENCHMARK.md").read_text()
    assert text == _report().render(RESULTS), (
        "BENCHMARK.md differs from what bench/report.py prints: run `python3 bench/report.py`"
    )


def test_every_result_file_has_a_section():
    report = _report()
    names = {name for name, _ in report.SECTIONS}
    assert {p.name for p in RESULTS.glob("*.json")} <= names


def test_a_changed_figure_changes_the_document(tmp_path):
    report = _report()
    shutil.copytree(RESULTS, tmp_path / "results")
    path = tmp_path / "results" / "nn_threads1.json"
    rows = json.loads(path.read_text())
    for r in rows:
        if r["engine"] == "lidarnn exact" and "iterations" not in r:
            r["query_ms"] = 0.25  # under the 0.5 ms goal
    path.write_text(json.dumps(rows))
    before, after = report.render(RESULTS), report.render(tmp_path / "results")
    assert before != after
    goal = next(line for line in after.splitlines() if line.startswith("| 14,400 queries"))
    assert goal.endswith("| yes |"), goal


def test_drive_labels():
    report = _report()
    assert report.drive_label("sim-street-10mps-20dps") == "street, 10 m/s, 20 deg/s"
    assert report.drive_label("sim-street-5mps-0dps") == "street, 5 m/s"
    assert report.drive_label("kitti-hdl64") == "kitti-hdl64"


DOCS = [ROOT / "README.md", ROOT / "BENCHMARK.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc):
    missing = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # a URL or an anchor in the same page
        path = target.split("#", 1)[0]
        if not (doc.parent / path).exists():
            missing.append(target)
    assert not missing, f"{doc.relative_to(ROOT)}: links to missing files: {missing}"
