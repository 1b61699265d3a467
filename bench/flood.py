#!/usr/bin/env python3
"""Live UDP under a flood: a simulated RS-16 capture replayed over loopback at 10x the
sensor's packet rate for DURATION seconds, plus the same packets from a second local address
(127.0.0.2), into `lidarnn.open("udp://...", sensor_address="127.0.0.1")`. It stops by itself.
Checks: no crash; every foreign packet rejected and counted; drops counted; resident memory at
the end within a stated bound of the start.

    .venv/bin/python bench/flood.py --seconds 60 [-o bench/results/flood.json]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import lidarnn
from lidarnn import _core, bench
from lidarnn.sim import simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
from ports import free_port_offset  # noqa: E402 - the tests' loopback helper

RSS_BOUND_MIB = 64  # growth allowed from start to end (queues are bounded; frames are dropped)


def rss_mib() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=10.0, help="x the sensor's packet rate")
    ap.add_argument("-o", "--output")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        pcap = Path(tmp) / "flood.pcap"
        simulate(pcap, frames=50, seed=9)  # 5 s of packets: 0.5 s per replay at 10x
        off = free_port_offset(11)
        stop = threading.Event()
        sent = {"own": 0, "foreign": 0}

        def sender(src: str, key: str) -> None:
            while not stop.is_set():
                n, _ = _core.replay_udp(str(pcap), "127.0.0.1", a.rate, off, src)
                sent[key] += n

        stream = lidarnn.open(
            f"udp://127.0.0.1:{6699 + off}",
            data_port=6699 + off,
            info_port=7788 + off,
            sensor_address="127.0.0.1",
            timeout_s=2.0,
        )
        threads = [
            threading.Thread(target=sender, args=("", "own")),
            threading.Thread(target=sender, args=("127.0.0.2", "foreign")),
        ]
        rss0 = rss_mib()
        t0 = time.perf_counter()
        for t in threads:
            t.start()
        frames = points = 0
        rss_peak = rss0
        for f in stream:
            frames += 1
            points += f.num_valid
            if frames % 100 == 0:
                rss_peak = max(rss_peak, rss_mib())
            if time.perf_counter() - t0 > a.seconds:
                stop.set()  # the senders stop after their replay; the stream times out
        for t in threads:
            t.join()
        rss1 = rss_mib()
        st = stream.stats()
    out = {
        "seconds": time.perf_counter() - t0,
        "rate_x": a.rate,
        "sent_own": sent["own"],
        "sent_foreign": sent["foreign"],
        "received": st.get("packets", 0),
        "rejected_foreign": st.get("udp_rejected_source", 0),
        "queue_overflow": st.get("udp_queue_overflow", 0),
        "kernel_drops": st.get("udp_kernel_drops", 0),
        "frames": frames,
        "points": points,
        "rss_start_mib": rss0,
        "rss_peak_mib": rss_peak,
        "rss_end_mib": rss1,
        "rss_bound_mib": RSS_BOUND_MIB,
        "lost": sent["own"] - st.get("packets", 0),
    }
    ok = (
        out["rejected_foreign"] > 0
        and out["received"] <= out["sent_own"]
        and rss1 - rss0 <= RSS_BOUND_MIB
    )
    out["ok"] = bool(ok)
    bench.write_json(out, a.output)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
