#!/usr/bin/env python3
"""Seed corpora for the fuzz targets, cut from the real captures in shared/data (or
$LIDARNN_DATA) into build/fuzz/seeds/<target>/. Nothing from the data enters the repository.

    python fuzz/make_seeds.py [--data DIR] [--out build/fuzz/seeds]
"""

from __future__ import annotations

import argparse
import os
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def udp_payloads(pcap: Path, limit: int = 4000):
    """(dst_port, payload) of the IPv4/UDP packets of a classic pcap (Ethernet, 802.1Q)."""
    b = pcap.read_bytes()
    magic = b[:4]
    endian = "<" if magic in (b"\xd4\xc3\xb2\xa1", b"\x4d\x3c\xb2\xa1") else ">"
    linktype = struct.unpack(endian + "I", b[20:24])[0]
    pos, n = 24, 0
    while pos + 16 <= len(b) and n < limit:
        incl = struct.unpack(endian + "I", b[pos + 8:pos + 12])[0]
        frame = b[pos + 16:pos + 16 + incl]
        pos += 16 + incl
        off = {1: 14, 113: 16, 101: 0}.get(linktype)
        if off is None:
            continue
        if linktype == 1:
            etype = struct.unpack(">H", frame[12:14])[0]
            while etype in (0x8100, 0x88A8) and len(frame) >= off + 4:
                etype = struct.unpack(">H", frame[off + 2:off + 4])[0]
                off += 4
        ip = frame[off:]
        if len(ip) < 28 or ip[0] >> 4 != 4 or ip[9] != 17:
            continue
        ihl = (ip[0] & 15) * 4
        port = struct.unpack(">H", ip[ihl + 2:ihl + 4])[0]
        yield port, ip[ihl + 8:]
        n += 1


def framed(records, sensor_byte: int = 0) -> bytes:
    out = bytearray([sensor_byte, 0])
    for port, payload in records:
        out += struct.pack("<HH", port, len(payload)) + payload
    return bytes(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=os.environ.get("LIDARNN_DATA", ROOT.parent / "shared" / "data"))
    ap.add_argument("--out", default=ROOT / "build" / "fuzz" / "seeds")
    a = ap.parse_args()
    data, out = Path(a.data), Path(a.out)
    if not data.is_dir():
        print(f"make_seeds: no data folder {data} (set LIDARNN_DATA)", file=sys.stderr)
        return 2
    for t in ("fuzz_reader", "fuzz_pcap", "fuzz_calibration", "fuzz_formats"):
        (out / t).mkdir(parents=True, exist_ok=True)
    pcaps = sorted(data.glob("*/*.pcap"))
    try:  # no real RS-16 capture exists: the simulator's packets seed that decoder
        sys.path.insert(0, str(ROOT / "python"))
        from lidarnn.sim import simulate
        sim = out / "rs16-simulated" / "sim.pcap"
        sim.parent.mkdir(parents=True, exist_ok=True)
        simulate(sim, frames=1, seed=1)
        pcaps.append(sim)
    except ImportError as e:
        print(f"make_seeds: no simulated RS-16 seed ({e})", file=sys.stderr)
    for pcap in pcaps:
        recs = list(udp_payloads(pcap))
        # a few data packets and every distinct info packet length: enough to reach the decoders
        by_port: dict[int, list] = {}
        for port, p in recs:
            by_port.setdefault(port, []).append((port, p))
        pick = []
        for port, lst in by_port.items():
            pick += lst[:40]
        (out / "fuzz_reader" / f"{pcap.parent.name}.bin").write_bytes(framed(pick))
        (out / "fuzz_pcap" / f"{pcap.parent.name}.pcap").write_bytes(pcap.read_bytes()[:120_000])
    for i, pat in enumerate(("robosense-rs16-calibration/angle.csv",
                             "robosense-helios16p/RobosenseHelios16P_calibration.csv",
                             "velodyne-vlp16-dual-nebula/VLP16_calibration.yaml",
                             "velodyne-vlp32c-nebula/VLP32_calibration.yaml")):
        p = data / pat
        if p.exists():
            (out / "fuzz_calibration" / p.name).write_bytes(bytes([i]) + p.read_bytes())
    for i, pat in enumerate(("robosense-helios16p/*.pcd", "scan-pair-hdl32/small_gicp/*.ply",
                             "scan-pair-hdl32/fast_gicp/*.pcd")):
        for p in sorted(data.glob(pat))[:2]:
            (out / "fuzz_formats" / p.name).write_bytes(bytes([i % 3]) + p.read_bytes()[:200_000])
    print(f"seeds -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
