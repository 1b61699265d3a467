"""The malformed-capture corpus, generated from the real captures: every variant is a
(name, expectation) pair and a pcap. Run as a script to write the corpus to a folder:

    python tests/python/malformed.py OUT_DIR [--data DIR]

Expectations are what a test asserts about `lidarnn info` on the variant: the exit code (0, or
2 for a file that is not a capture) and, where the damage touches only some packets, that every
frame the damage does not touch is still produced (frames >= intact - damaged).
"""

from __future__ import annotations

import random
import struct
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pcaptools as pt  # noqa: E402

CAPTURES = [
    "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap",
    "velodyne-hdl32e-veloview/monterey-first-100-packets.pcap",
    "velodyne-vlp32c-nebula",
    "velodyne-vlp16-dual-nebula/vlp16_dual_4frames_DERIVED_from_rosbag.pcap",
    "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap",
]


@dataclass
class Variant:
    name: str
    data: bytes
    exit_code: int = 0
    min_frames: int = 0  # at least this many frames still come out
    counter: str | None = None  # a counter that must be > 0 (the damage was seen and counted)


def read_records(path: Path, limit: int = 2500):
    """(stamp_ns, frame bytes) of a little- or big-endian classic pcap, and its link type."""
    b = path.read_bytes()
    magic = struct.unpack("<I", b[:4])[0]
    e = "<" if magic in (pt.MAGIC_MICROSECONDS, pt.MAGIC_NANOSECONDS) else ">"
    m = struct.unpack(e + "I", b[:4])[0]
    scale = 1 if m == pt.MAGIC_NANOSECONDS else 1000
    linktype = struct.unpack(e + "I", b[20:24])[0]
    out, pos = [], 24
    while pos + 16 <= len(b) and len(out) < limit:
        sec, sub, incl, _ = struct.unpack(e + "IIII", b[pos : pos + 16])
        out.append((sec * 10**9 + sub * scale, b[pos + 16 : pos + 16 + incl]))
        pos += 16 + incl
    return out, linktype


def to_pcap(records, linktype) -> bytes:
    import tempfile

    with tempfile.NamedTemporaryFile(suffix=".pcap") as f:
        pt.write_pcap_frames(f.name, records, linktype)
        return Path(f.name).read_bytes()


def udp_offset(frame: bytes, linktype: int) -> int | None:
    """Offset of the UDP payload in an Ethernet / VLAN frame, or None."""
    if linktype != pt.LINKTYPE_ETHERNET or len(frame) < 14:
        return None
    off, et = 14, struct.unpack(">H", frame[12:14])[0]
    while et == pt.ETHERTYPE_VLAN and len(frame) >= off + 4:
        et, off = struct.unpack(">H", frame[off + 2 : off + 4])[0], off + 4
    if et != pt.ETHERTYPE_IPV4 or len(frame) < off + 28 or frame[off + 9] != 17:
        return None
    return off + (frame[off] & 15) * 4 + 8


def variants(path: Path, intact_frames: int, rng_seed: int = 1):
    """Every malformation of one real capture."""
    rng = random.Random(rng_seed)
    recs, lt = read_records(path)
    good = to_pcap(recs, lt)
    n = len(recs)
    per_frame = max(1, n // max(intact_frames, 1))
    udp = [i for i, (_, f) in enumerate(recs) if udp_offset(f, lt) is not None]
    yield Variant("intact", good, 0, intact_frames)
    # truncation at every layer: file header, record header, link, IP, UDP, payload
    yield Variant("truncated-file-header", good[:13], 2)
    base = 24 + 16 + len(recs[0][1])
    for name, cut in (
        ("truncated-record-header", base + 7),
        ("truncated-in-link", base + 16 + 9),
        ("truncated-in-ip", base + 16 + 20),
        ("truncated-in-udp", base + 16 + 38),
        ("truncated-in-payload", base + 16 + 300),
    ):
        yield Variant(name, good[:cut], 0)
    yield Variant(
        "truncated-mid-file",
        good[: len(good) // 2],
        0,
        max(intact_frames // 2 - 2, 0),
        "truncation",
    )
    yield Variant("bad-magic", b"\x00\x11\x22\x33" + good[4:], 2)
    # bit flips anywhere in 40 packets' payloads: the rest of the stream is intact
    flip = list(recs)
    hit = rng.sample(udp, min(40, len(udp)))
    for i in hit:
        stamp, f = flip[i]
        off = udp_offset(f, lt)
        fb = bytearray(f)
        for _ in range(8):
            k = rng.randrange(off, len(fb))
            fb[k] ^= 1 << rng.randrange(8)
        flip[i] = (stamp, bytes(fb))
    yield Variant("bit-flips", to_pcap(flip, lt), 0, intact_frames - len(hit) - 2)
    # wrong lengths: 20 payloads one byte short (the UDP/IP lengths told the truth about that)
    short = list(recs)
    for i in udp[5:25]:
        stamp, f = short[i]
        short[i] = (stamp, f[:-1])
    yield Variant(
        "short-payloads", to_pcap(short, lt), 0, intact_frames - 20 // per_frame - 3, "malformed"
    )
    # foreign traffic between every packet: other ports and junk payloads
    foreign = []
    for k, (stamp, f) in enumerate(recs):
        foreign.append((stamp, f))
        if k % 3 == 0:
            d = pt.Datagram(
                payload=bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))),
                stamp_ns=stamp,
                src_port=5353,
                dst_port=5353,
            )
            foreign.append((stamp, pt.link_frame(lt, pt.ipv4_udp(d, k))))
    if lt == pt.LINKTYPE_ETHERNET:
        yield Variant("foreign-traffic", to_pcap(foreign, lt), 0, intact_frames)
    yield Variant("duplicates", to_pcap([r for r in recs for _ in (0, 1)], lt), 0, intact_frames)
    swapped = list(recs)
    for i in range(0, n - 1, 7):
        swapped[i], swapped[i + 1] = swapped[i + 1], swapped[i]
    yield Variant("reordered", to_pcap(swapped, lt), 0, intact_frames - 1)
    back = [(s - (10**9 if n // 3 <= i < n // 2 else 0), f) for i, (s, f) in enumerate(recs)]
    yield Variant("time-backwards", to_pcap(back, lt), 0, intact_frames)
    # azimuth jump: a block of packets dropped mid-stream (the sensor skipping 50 packets)
    yield Variant(
        "azimuth-jump",
        to_pcap(recs[: n // 2] + recs[n // 2 + 50 :], lt),
        0,
        intact_frames - 50 // per_frame - 2,
    )
    # info packets (DIFOP / position) missing, and an info packet changing mid-stream
    sizes = {}
    for i in udp:
        off = udp_offset(recs[i][1], lt)
        sizes.setdefault(len(recs[i][1]) - off, []).append(i)
    data_len = max(sizes, key=lambda s: len(sizes[s]))
    info = [i for s, idx in sizes.items() if s != data_len for i in idx]
    if info:
        drop = set(info)
        yield Variant(
            "missing-info-packets",
            to_pcap([r for i, r in enumerate(recs) if i not in drop], lt),
            0,
            max(intact_frames - 2, 1),
        )
        changed = list(recs)
        for i in info[len(info) // 2 :]:
            stamp, f = changed[i]
            off = udp_offset(f, lt)
            fb = bytearray(f)
            for k in range(off + 40, min(len(fb), off + 120)):
                fb[k] ^= 0x5A
            changed[i] = (stamp, bytes(fb))
        yield Variant("info-changes-mid-stream", to_pcap(changed, lt), 0, max(intact_frames - 2, 1))


def main() -> int:
    import argparse
    import os

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    here = Path(__file__).resolve().parents[2]
    ap.add_argument(
        "--data", default=os.environ.get("LIDARNN_DATA", here.parent / "shared" / "data")
    )
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for rel in CAPTURES:
        p = Path(a.data) / rel
        if p.is_dir():
            p = next(iter(sorted(p.glob("*.pcap"))), p)
        if not p.is_file():
            continue
        for v in variants(p, 0):
            (out / f"{p.parent.name}--{v.name}.pcap").write_bytes(v.data)
    print(f"corpus -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
