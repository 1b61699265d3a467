#!/usr/bin/env python3
"""docs/rerun_demo.png: the Rerun view of the demo drive, taken headless.

Runs ``lidarnn odometry --rerun`` on a simulated drive, serves the recording with Rerun's web
viewer (``rerun --serve-web``), opens it in headless Chromium (software WebGL: SwiftShader) and
saves a screenshot at the last frame. Needs rerun-sdk (``.[viewer]``), Debian's ``chromium`` and
the PyPI package ``playwright`` (driving that Chromium; no browser download):

    PYTHONPATH=python .venv/bin/python docs/rerun_screenshot.py [--out docs/rerun_demo.png]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import quote

REPO = Path(__file__).resolve().parents[1]


def record(tmp: Path) -> Path:
    """The demo drive (as `make demo` simulates it, fewer frames) and its odometry recording."""
    lidarnn = [sys.executable, "-m", "lidarnn"]
    pcap, rrd = tmp / "demo.pcap", tmp / "demo.rrd"
    sim = [
        "simulate",
        "-o",
        str(pcap),
        "--frames",
        "15",
        "--speed-mps",
        "10",
        "--yaw-rate-dps",
        "20",
    ]
    subprocess.run([*lidarnn, *sim], check=True)
    odo = ["odometry", str(pcap), "-o", str(tmp / "t.tum"), "--rerun", str(rrd)]
    subprocess.run([*lidarnn, *odo], check=True, stdout=subprocess.DEVNULL)
    return rrd


def screenshot(rrd: Path, out: Path, wait_s: float) -> None:
    from playwright.sync_api import sync_playwright

    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    web, grpc = 9090, 9876
    server = subprocess.Popen(  # its own session: the wrapper's viewer child goes with it
        [rerun, "--serve-web", str(rrd), "--web-viewer-port", str(web), "--port", str(grpc)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        time.sleep(5)
        url = f"http://127.0.0.1:{web}?url=" + quote(
            f"rerun+http://localhost:{grpc}/relay", safe=""
        )
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=shutil.which("chromium") or "/usr/bin/chromium",
                args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                      "--ignore-gpu-blocklist"],
            )  # fmt: skip
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(url)
            time.sleep(wait_s)  # the wasm viewer loads, then renders in software
            page.screenshot(path=str(out))
            browser.close()
        # kept small for the repository: 1200 px wide, 128 colours (ImageMagick)
        subprocess.run(["convert", str(out), "-resize", "1200x", "-colors", "128", f"PNG8:{out}"],
                       check=True)  # fmt: skip
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "rerun_demo.png"))
    ap.add_argument("--wait-s", type=float, default=60.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        screenshot(record(Path(tmp)), Path(a.out), a.wait_s)
    print(f"-> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
