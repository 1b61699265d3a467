"""ouster-sdk's decoding of a capture, timed, for bench/frontend.py (run by the Python of
ouster-sdk's venv, build/venv-ouster, which `make ouster-oracle` makes).

    build/venv-ouster/bin/python bench/ouster_peer.py CAPTURE.pcap META.json

Reads one line per repetition on stdin (the number of passes over the capture) and answers one
JSON line: {"seconds": ..., "points": ..., "version": ...}. A pass is what a user of ouster-sdk
writes: its pcap reader (``open_source``) and ``XYZLut`` (sensor frame, made once per pass
from the source's metadata) over every frame, both
returns where the profile has two, the points with a range counted. The process stays up
between repetitions, so the caller alternates with its own runs and imports are not timed.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np


def one_pass(pcap: str, meta: str) -> int:
    from ouster.sdk import core, open_source

    points = 0
    source = open_source(pcap, meta=[meta])
    xyzlut = core.XYZLut(source.sensor_info[0])  # per capture, as lidarnn.open computes its own
    for frames in source:
        f = frames[0]
        for name in ("RANGE", "RANGE2"):
            if name in f.fields:
                rng = f.field(name)
                xyz = xyzlut(rng)
                assert xyz.shape[:2] == rng.shape
                points += int(np.count_nonzero(rng))
    return points


def main(argv: list[str]) -> int:
    import ouster.sdk

    pcap, meta = argv[1], argv[2]
    one_pass(pcap, meta)  # warm: files cached, lazy imports done
    for line in sys.stdin:
        passes = int(line)
        t0 = time.perf_counter()
        points = sum(one_pass(pcap, meta) for _ in range(passes))
        dt = time.perf_counter() - t0
        print(json.dumps({"seconds": dt, "points": points, "version": ouster.sdk.__version__}))
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
