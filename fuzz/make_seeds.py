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


def datagrams(records, filtered: bool) -> bytes:
    """fuzz_udp's input: the URI's port from the data port (2368: Velodyne, else 6699), the
    queue's bounds at their largest, every datagram from 127.0.0.1 (the sensor_address when
    filtered), info-port payloads flagged."""
    info_ports = {7788, 8308}
    pick = 1 if any(port == 2368 for port, _ in records) else 0
    out = bytearray([(pick << 1) | int(filtered), 255, 255, 0])
    for port, payload in records:
        out += bytes([1, int(port in info_ports)]) + struct.pack("<H", len(payload)) + payload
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
    for t in ("fuzz_reader", "fuzz_pcap", "fuzz_calibration", "fuzz_formats", "fuzz_bag", "fuzz_udp"):
        (out / t).mkdir(parents=True, exist_ok=True)
    pcaps = sorted(data.glob("*/*.pcap"))
    try:  # no real RS-16 capture exists: the simulator's packets seed that decoder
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
        for filtered in (False, True):
            (out / "fuzz_udp" / f"{pcap.parent.name}-{int(filtered)}.bin").write_bytes(
                datagrams(pick, filtered))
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
    synthetic_format_seeds(out / "fuzz_formats")
    bag_seeds(out / "fuzz_bag", data, pcaps)
    print(f"seeds -> {out}", file=sys.stderr)
    return 0


def _lzf_literals_and_repeat(raw: bytes) -> bytes:
    """A valid LZF stream (liblzf's format) for raw: literal runs of <= 32 bytes, and one back
    reference (a repeat of the 4 bytes before) where raw repeats them, so both codes are seeded."""
    out, i = bytearray(), 0
    while i < len(raw):
        if i >= 4 and raw[i:i + 4] == raw[i - 4:i]:
            out += bytes([(2 << 5) | 0, 3])  # length 2 + 2 = 4, offset 3 + 1 = 4 back
            i += 4
            continue
        run = raw[i:i + 32]
        j = next((k for k in range(4, len(run)) if run[k:k + 4] == run[k - 4:k]), len(run))
        run = run[:max(1, j)]
        out += bytes([len(run) - 1]) + run
        i += len(run)
    return bytes(out)


def synthetic_format_seeds(d: Path) -> None:
    """Every variant the readers take, small: PCD ascii / binary / binary_compressed, PLY ascii /
    little / big endian, KITTI .bin, .npy and .npz points. Byte 0 picks the
    suffix as fuzz_formats.py does (.pcd .ply .bin .npy .npz)."""
    import io
    import tempfile

    import numpy as np
    try:
        from lidarnn import formats
    except ImportError as e:
        print(f"make_seeds: no synthetic format seeds ({e})", file=sys.stderr)
        return
    rng = np.random.default_rng(7)
    xyz = rng.uniform(-20, 20, (24, 3)).astype(np.float32)
    xyz[8:12] = xyz[4:8]  # repeats, for the LZF back reference
    inten = rng.uniform(0, 255, 24).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for name, fn in (("ascii.pcd", lambda p: formats.write_pcd(p, xyz, {"intensity": inten}, binary=False)),
                         ("binary.pcd", lambda p: formats.write_pcd(p, xyz, {"intensity": inten})),
                         ("ascii.ply", lambda p: formats.write_ply(p, xyz, {"intensity": inten}, binary=False)),
                         ("binary.ply", lambda p: formats.write_ply(p, xyz, {"intensity": inten})),
                         ("kitti.bin", lambda p: formats.write_kitti_bin(p, xyz, inten))):
            fn(t / name)
            code = {".pcd": 0, ".ply": 1, ".bin": 2}[Path(name).suffix]
            (d / f"synthetic-{name}").write_bytes(bytes([code]) + (t / name).read_bytes())
    # binary_compressed PCD: column-major x, y, z, intensity, LZF-packed
    raw = b"".join(np.ascontiguousarray(c, "<f4").tobytes() for c in (*xyz.T, inten))
    packed = _lzf_literals_and_repeat(raw)
    head = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
            "COUNT 1 1 1 1\nWIDTH 24\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 24\n"
            "DATA binary_compressed\n").encode()
    (d / "synthetic-compressed.pcd").write_bytes(
        bytes([0]) + head + struct.pack("<II", len(packed), len(raw)) + packed)
    # big-endian PLY with a uchar and a double property
    v = np.zeros(24, dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("c", "u1"), ("t", ">f8")])
    v["x"], v["y"], v["z"] = xyz.T
    v["t"] = np.arange(24) * 1e-3
    head = ("ply\nformat binary_big_endian 1.0\nelement vertex 24\nproperty float x\n"
            "property float y\nproperty float z\nproperty uchar c\nproperty double t\n"
            "end_header\n").encode()
    (d / "synthetic-big-endian.ply").write_bytes(bytes([1]) + head + v.tobytes())
    buf = io.BytesIO()
    np.save(buf, np.c_[xyz, inten])
    (d / "synthetic.npy").write_bytes(bytes([3]) + buf.getvalue())
    buf = io.BytesIO()
    np.savez(buf, xyz=xyz, intensity=inten)
    (d / "synthetic-points.npz").write_bytes(bytes([4]) + buf.getvalue())


def write_scan_bag(folder: Path, msgtype: str, packets, per_message: int, mcap: bool) -> None:
    """A rosbag2 folder of one packet-scan topic (`msgtype`, lidarnn's shipped definition)."""
    import inspect

    import numpy as np
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    from lidarnn.bag import _BUILTIN
    pkg, _, scan = msgtype.split("/")
    packet = scan.replace("Scan", "Packet")
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name in (packet, scan):
        types.update(get_types_from_msg((_BUILTIN / pkg / f"{name}.msg").read_text(),
                                        f"{pkg}/msg/{name}"))
    ts.register(types)
    Packet, Scan = ts.types[f"{pkg}/msg/{packet}"], ts.types[msgtype]
    Time, Header = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    fields = {f for f in Packet.__dataclass_fields__}
    kw = {"version": 8} if "version" in inspect.signature(Writer).parameters else {}
    if mcap:
        kw["storage_plugin"] = StoragePlugin.MCAP
    with Writer(folder, **kw) as w:
        conn = w.add_connection("/packets", msgtype, typestore=ts)
        for i in range(0, len(packets), per_message):
            chunk = packets[i:i + per_message]
            pk = []
            for stamp_ns, payload in chunk:
                t = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
                if "size" in fields:  # robosense: a 1500-byte buffer and its length
                    buf = np.zeros(1500, np.uint8)
                    buf[:len(payload)] = np.frombuffer(payload, np.uint8)
                    pk.append(Packet(stamp=t, is_difop=0, data=buf, size=len(payload)))
                else:
                    pk.append(Packet(stamp=t, data=np.frombuffer(payload[:1206].ljust(1206, b"\0"),
                                                                 np.uint8)))
            msg = Scan(header=Header(stamp=pk[0].stamp, frame_id="lidar"), packets=pk)
            w.write(conn, chunk[0][0], ts.serialize_cdr(msg, msgtype))


def bag_seeds(d: Path, data: Path, pcaps) -> None:
    """Small bags in both storages, as fuzz_bag.py frames them: [storage/open byte][u16 yaml
    length][metadata.yaml][storage file]; packets of the simulated RS-16 and of a real VLP-16."""
    import shutil
    import tempfile
    try:
        import rosbags  # noqa: F401
    except ImportError as e:
        print(f"make_seeds: no bag seeds ({e})", file=sys.stderr)
        return
    sources = []
    for pcap, msgtype in ((d.parent / "rs16-simulated" / "sim.pcap", "robosense_msgs/msg/RobosenseScan"),
                          (data / "velodyne-vlp16-veloview" / "vlp-16-test-90deg-1-50-frames.pcap",
                           "velodyne_msgs/msg/VelodyneScan")):
        if pcap.exists():
            pk = [(1_700_000_000_000_000_000 + 1_000_000 * i, p)
                  for i, (port, p) in enumerate(udp_payloads(pcap, 2000)) if len(p) in (1206, 1248)]
            sources.append((pcap.parent.name, msgtype, pk[:12]))
    with tempfile.TemporaryDirectory() as tmp:
        for name, msgtype, pk in sources:
            for kind, suffix in ((0, ".db3"), (1, ".mcap")):
                folder = Path(tmp) / "bag"
                shutil.rmtree(folder, ignore_errors=True)
                write_scan_bag(folder, msgtype, pk, 4, mcap=bool(kind))
                meta = (folder / "metadata.yaml").read_text().replace(
                    next(folder.glob(f"*{suffix}")).name, f"bag_0{suffix}").encode()
                storage = next(folder.glob(f"*{suffix}")).read_bytes()
                for open_file in (0, 2):
                    (d / f"{name}-{kind | open_file}{suffix}").write_bytes(
                        bytes([kind | open_file]) + struct.pack("<H", len(meta)) + meta + storage)


if __name__ == "__main__":
    sys.exit(main())
