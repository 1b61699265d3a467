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
        incl = struct.unpack(endian + "I", b[pos + 8 : pos + 12])[0]
        frame = b[pos + 16 : pos + 16 + incl]
        pos += 16 + incl
        off = {1: 14, 113: 16, 101: 0}.get(linktype)
        if off is None:
            continue
        if linktype == 1:
            etype = struct.unpack(">H", frame[12:14])[0]
            while etype in (0x8100, 0x88A8) and len(frame) >= off + 4:
                etype = struct.unpack(">H", frame[off + 2 : off + 4])[0]
                off += 4
        ip = frame[off:]
        if len(ip) < 28 or ip[0] >> 4 != 4 or ip[9] != 17:
            continue
        ihl = (ip[0] & 15) * 4
        port = struct.unpack(">H", ip[ihl + 2 : ihl + 4])[0]
        yield port, ip[ihl + 8 :]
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


OUSTER_PROFILES = [
    "LEGACY",
    "RNG19_RFL8_SIG16_NIR16",
    "RNG19_RFL8_SIG16_NIR16_DUAL",
    "RNG15_RFL8_NIR8",
    "FUSA_RNG15_RFL8_NIR8_DUAL",
]


def ouster_seeds(out: Path, folder: Path) -> None:
    """fuzz_ouster: each capture's first lidar packets and an IMU packet, behind the header
    bytes that make fuzz_ouster's metadata of the same shape; fuzz_ouster_metadata: the JSONs."""
    import json

    for meta_path in sorted(folder.glob("*.json")):
        text = meta_path.read_bytes()
        (out / "fuzz_ouster_metadata" / meta_path.name).write_bytes(text)
        meta = json.loads(text)
        fmt = meta.get("lidar_data_format", meta.get("data_format", {}))
        profile = OUSTER_PROFILES.index(fmt.get("udp_profile_lidar", "LEGACY"))
        beams = [16, 32, 64, 128].index(fmt["pixels_per_column"])
        per_packet = [8, 16, 32, 64].index(fmt["columns_per_packet"])
        columns = [512, 1024, 2048].index(fmt["columns_per_frame"])
        recs = list(udp_payloads(meta_path.with_suffix(".pcap"), limit=400))
        lidar = [p for port, p in recs if port == 7502][:2]
        imu = [p for port, p in recs if port == 7503][:1]
        body = b"".join(struct.pack("<H", len(p)) + p for p in lidar + imu)
        head = bytes([profile, beams, per_packet | columns << 2, 0])
        (out / "fuzz_ouster" / f"{meta_path.stem}.bin").write_bytes(head + body)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--data", default=os.environ.get("LIDARNN_DATA", ROOT.parent / "shared" / "data")
    )
    ap.add_argument("--out", default=ROOT / "build" / "fuzz" / "seeds")
    a = ap.parse_args()
    data, out = Path(a.data), Path(a.out)
    if not data.is_dir():
        print(f"make_seeds: no data folder {data} (set LIDARNN_DATA)", file=sys.stderr)
        return 2
    for t in (
        "fuzz_reader",
        "fuzz_pcap",
        "fuzz_calibration",
        "fuzz_formats",
        "fuzz_bag",
        "fuzz_udp",
        "fuzz_pointcloud2",
        "fuzz_sequence",
        "fuzz_ouster",
        "fuzz_ouster_metadata",
    ):
        (out / t).mkdir(parents=True, exist_ok=True)
    ouster_seeds(out, data / "ouster-sdk-pcaps")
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
                datagrams(pick, filtered)
            )
        (out / "fuzz_pcap" / f"{pcap.parent.name}.pcap").write_bytes(pcap.read_bytes()[:120_000])
    for i, pat in enumerate(
        (
            "robosense-rs16-calibration/angle.csv",
            "robosense-helios16p/RobosenseHelios16P_calibration.csv",
            "velodyne-vlp16-dual-nebula/VLP16_calibration.yaml",
            "velodyne-vlp32c-nebula/VLP32_calibration.yaml",
        )
    ):
        p = data / pat
        if p.exists():
            (out / "fuzz_calibration" / p.name).write_bytes(bytes([i]) + p.read_bytes())
    for i, pat in enumerate(
        (
            "robosense-helios16p/*.pcd",
            "scan-pair-hdl32/small_gicp/*.ply",
            "scan-pair-hdl32/fast_gicp/*.pcd",
        )
    ):
        for p in sorted(data.glob(pat))[:2]:
            (out / "fuzz_formats" / p.name).write_bytes(bytes([i % 3]) + p.read_bytes()[:200_000])
    synthetic_format_seeds(out / "fuzz_formats")
    bag_seeds(out / "fuzz_bag", data, pcaps)
    pointcloud2_seeds(out / "fuzz_pointcloud2")
    sequence_seeds(out / "fuzz_sequence")
    print(f"seeds -> {out}", file=sys.stderr)
    return 0


def _lzf_literals_and_repeat(raw: bytes) -> bytes:
    """A valid LZF stream (liblzf's format) for raw: literal runs of <= 32 bytes, and one back
    reference (a repeat of the 4 bytes before) where raw repeats them, so both codes are seeded."""
    out, i = bytearray(), 0
    while i < len(raw):
        if i >= 4 and raw[i : i + 4] == raw[i - 4 : i]:
            out += bytes([(2 << 5) | 0, 3])  # length 2 + 2 = 4, offset 3 + 1 = 4 back
            i += 4
            continue
        run = raw[i : i + 32]
        j = next((k for k in range(4, len(run)) if run[k : k + 4] == run[k - 4 : k]), len(run))
        run = run[: max(1, j)]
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
        for name, fn in (
            ("ascii.pcd", lambda p: formats.write_pcd(p, xyz, {"intensity": inten}, binary=False)),
            ("binary.pcd", lambda p: formats.write_pcd(p, xyz, {"intensity": inten})),
            ("ascii.ply", lambda p: formats.write_ply(p, xyz, {"intensity": inten}, binary=False)),
            ("binary.ply", lambda p: formats.write_ply(p, xyz, {"intensity": inten})),
            ("kitti.bin", lambda p: formats.write_kitti_bin(p, xyz, inten)),
        ):
            fn(t / name)
            code = {".pcd": 0, ".ply": 1, ".bin": 2}[Path(name).suffix]
            (d / f"synthetic-{name}").write_bytes(bytes([code]) + (t / name).read_bytes())
    # binary_compressed PCD: column-major x, y, z, intensity, LZF-packed
    raw = b"".join(np.ascontiguousarray(c, "<f4").tobytes() for c in (*xyz.T, inten))
    packed = _lzf_literals_and_repeat(raw)
    head = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
        "COUNT 1 1 1 1\nWIDTH 24\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 24\n"
        "DATA binary_compressed\n"
    ).encode()
    (d / "synthetic-compressed.pcd").write_bytes(
        bytes([0]) + head + struct.pack("<II", len(packed), len(raw)) + packed
    )
    # big-endian PLY with a uchar and a double property
    v = np.zeros(24, dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("c", "u1"), ("t", ">f8")])
    v["x"], v["y"], v["z"] = xyz.T
    v["t"] = np.arange(24) * 1e-3
    head = (
        "ply\nformat binary_big_endian 1.0\nelement vertex 24\nproperty float x\n"
        "property float y\nproperty float z\nproperty uchar c\nproperty double t\n"
        "end_header\n"
    ).encode()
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
        types.update(
            get_types_from_msg((_BUILTIN / pkg / f"{name}.msg").read_text(), f"{pkg}/msg/{name}")
        )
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
            chunk = packets[i : i + per_message]
            pk = []
            for stamp_ns, payload in chunk:
                t = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
                if "size" in fields:  # robosense: a 1500-byte buffer and its length
                    buf = np.zeros(1500, np.uint8)
                    buf[: len(payload)] = np.frombuffer(payload, np.uint8)
                    pk.append(Packet(stamp=t, is_difop=0, data=buf, size=len(payload)))
                else:
                    pk.append(
                        Packet(
                            stamp=t, data=np.frombuffer(payload[:1206].ljust(1206, b"\0"), np.uint8)
                        )
                    )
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
    for pcap, msgtype in (
        (d.parent / "rs16-simulated" / "sim.pcap", "robosense_msgs/msg/RobosenseScan"),
        (
            data / "velodyne-vlp16-veloview" / "vlp-16-test-90deg-1-50-frames.pcap",
            "velodyne_msgs/msg/VelodyneScan",
        ),
    ):
        if pcap.exists():
            pk = [
                (1_700_000_000_000_000_000 + 1_000_000 * i, p)
                for i, (port, p) in enumerate(udp_payloads(pcap, 2000))
                if len(p) in (1206, 1248)
            ]
            sources.append((pcap.parent.name, msgtype, pk[:12]))
    with tempfile.TemporaryDirectory() as tmp:
        for name, msgtype, pk in sources:
            for kind, suffix in ((0, ".db3"), (1, ".mcap")):
                folder = Path(tmp) / "bag"
                shutil.rmtree(folder, ignore_errors=True)
                write_scan_bag(folder, msgtype, pk, 4, mcap=bool(kind))
                meta = (
                    (folder / "metadata.yaml")
                    .read_text()
                    .replace(next(folder.glob(f"*{suffix}")).name, f"bag_0{suffix}")
                    .encode()
                )
                storage = next(folder.glob(f"*{suffix}")).read_bytes()
                for open_file in (0, 2):
                    (d / f"{name}-{kind | open_file}{suffix}").write_bytes(
                        bytes([kind | open_file]) + struct.pack("<H", len(meta)) + meta + storage
                    )


# fuzz_pointcloud2's inputs are cut at 64 KB, fuzz_sequence's at 300 KB: seeds stay under them
POINTCLOUD2_MAX_BYTES, SEQUENCE_MAX_BYTES = 60_000, 290_000


def _cloud_fields(frame: dict, layout: str) -> dict:
    """A simulated frame's per-point fields as the driver of ``layout`` publishes them."""
    rel_s = (frame["stamp_ns"] - frame["start_ns"]) * 1e-9
    inten = frame["intensity"].astype("f4")
    if layout == "velodyne":  # ring 0 the lowest laser, time s after the header stamp
        return {"intensity": inten, "ring": frame["ring"], "time": rel_s.astype("f4")}
    if layout == "ouster":  # ring 0 the top beam, t ns after the header stamp, range mm
        import numpy as np

        rng_mm = np.rint(np.linalg.norm(frame["xyz"], axis=1) * 1e3)
        return {
            "intensity": inten,
            "t": (rel_s * 1e9).astype("u4"),
            "reflectivity": frame["intensity"].astype("u2"),
            "ring": (frame["ring"].max() - frame["ring"]).astype("u2"),
            "ambient": frame["intensity"].astype("u2")[::-1].copy(),
            "range": np.where(np.isfinite(rng_mm), rng_mm, 0).astype("u4"),
        }
    # rslidar_sdk / Hesai: absolute seconds
    return {"intensity": inten, "ring": frame["ring"], "timestamp": frame["stamp_ns"] * 1e-9}


def _organized(frame: dict, beams: int, columns: int) -> tuple:
    """An organized (rings x columns) cloud of a simulated frame, NaN where no return, rows
    top down as ouster-ros publishes; fields as the ouster layout's."""
    import numpy as np

    fields = _cloud_fields(frame, "ouster")
    cell = (beams - 1 - frame["ring"].astype(np.int64)) * columns + frame["column"].astype(np.int64)
    xyz = np.full((beams * columns, 3), np.nan, np.float32)
    xyz[cell] = frame["xyz"]
    grid = {}
    for name, v in fields.items():
        grid[name] = np.zeros(beams * columns, v.dtype)
        grid[name][cell] = v
    grid["ring"] = np.repeat(np.arange(beams, dtype=np.uint16), columns)
    return xyz, grid


def pointcloud2_seeds(d: Path) -> None:
    """CDR-serialized sensor_msgs/msg/PointCloud2 messages of a simulated VLP-16 in firing order
    (as the ROS drivers publish): each driver layout, big-endian, organized, padded; the most
    columns of 200 / 160 / ... that keep a message under the 64 KB inputs."""
    try:
        from lidarnn import pointcloud2
        from lidarnn.sim import simulate_clouds
    except ImportError as e:
        print(f"make_seeds: no PointCloud2 seeds ({e})", file=sys.stderr)
        return
    ts = pointcloud2._humble()
    variants = [(layout, layout, {}) for layout in pointcloud2.LAYOUTS]
    variants += [
        ("velodyne-big-endian", "velodyne", {"bigendian": True}),
        ("rslidar-big-endian", "rslidar", {"bigendian": True}),
        ("velodyne-padded", "velodyne", {"point_step": 32, "pad_row": 16}),
        ("ouster-organized", "ouster", {"organized": True}),
    ]
    # and each small (12 columns, ~190 points), so that more mutations reach the header and fields
    sizes = [("", (200, 160, 120, 100, 80, 64, 48)), ("-small", (12,))]
    for (name, layout, opts), (size, tries) in ((v, z) for v in variants for z in sizes):
        for columns in tries:
            sim = simulate_clouds(beams="vlp16", columns=columns, frames=1, order="firing", seed=3)
            frame = sim["frames"][0]
            kw = {k: v for k, v in opts.items() if k in ("bigendian", "point_step")}
            if opts.get("organized"):
                xyz, fields = _organized(frame, 16, columns)
                kw["height"] = 16
            else:
                xyz, fields = frame["xyz"], _cloud_fields(frame, layout)
            if "pad_row" in opts:
                width = len(xyz) // kw.get("height", 1)
                kw["row_step"] = width * opts["point_step"] + opts["pad_row"]
            msg = pointcloud2.cloud_message(frame["start_ns"], xyz, fields, layout, **kw)
            raw = bytes(ts.serialize_cdr(msg, pointcloud2.POINTCLOUD2))
            if len(raw) <= POINTCLOUD2_MAX_BYTES:
                (d / f"{name}{size}-{columns}.cdr").write_bytes(raw)
                break


def sequence_input(
    files: list[tuple[str, bytes]], naming: int = 0, times_txt: bytes | None = None
) -> bytes:
    """fuzz_sequence's input: [u8 scan count - 1 | naming << 2 | times.txt << 4] then per file
    (times.txt first) [u8 suffix index][u32 length][bytes] (suffixes as
    fuzz_sequence.SUFFIXES: .bin .pcd .ply .npy)."""
    suffixes = (".bin", ".pcd", ".ply", ".npy")
    out = bytearray([(len(files) - 1) | (naming << 2) | ((times_txt is not None) << 4)])
    if times_txt is not None:
        files = [(".bin", times_txt)] + files
    for suffix, blob in files:
        out += bytes([suffixes.index(suffix)]) + struct.pack("<I", len(blob)) + blob
    return bytes(out)


def sequence_seeds(d: Path) -> None:
    """Folders of simulated VLP-16 scans as fuzz_sequence frames them, written with lidarnn's
    writers: KITTI .bin in laser order (with and without times.txt), PCD in firing order with and
    without a ring field, with relative and absolute point times, PLY and .npy, a NaN-heavy PCD,
    lidarnn's own frame files, and a KITTI folder with one scan cut short."""
    import io
    import tempfile

    import numpy as np

    try:
        import lidarnn
        from lidarnn import formats
        from lidarnn.sim import simulate_clouds
    except ImportError as e:
        print(f"make_seeds: no sequence seeds ({e})", file=sys.stderr)
        return
    by_order = {
        order: simulate_clouds(
            beams="vlp16", columns=200, frames=3, order=order, seed=5, speed_mps=4.0
        )["frames"]
        for order in ("laser", "firing")
    }

    def written(suffix: str, frame: dict, fields: str, nan_every: int = 0) -> bytes:
        xyz = frame["xyz"].copy()
        if nan_every:
            xyz[::nan_every] = np.nan
            xyz[1::nan_every] = np.nan
        fields = fields.split()
        extra = {"intensity": frame["intensity"]}
        if "ring" in fields:
            extra["ring"] = frame["ring"]
        if "time" in fields:
            extra["time"] = ((frame["stamp_ns"] - frame["start_ns"]) * 1e-9).astype("f4")
        if "timestamp" in fields:  # rslidar_sdk / Hesai: absolute seconds
            extra["timestamp"] = frame["stamp_ns"] * 1e-9
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"scan{suffix}"
            if suffix == ".bin":
                formats.write_kitti_bin(path, xyz, frame["intensity"] / np.float32(255))
            elif suffix == ".pcd":
                formats.write_pcd(path, xyz, extra)
            elif suffix == ".ply":
                formats.write_ply(path, xyz, extra)
            else:
                buf = io.BytesIO()
                np.save(buf, np.c_[xyz, frame["intensity"].astype("f4")])
                return buf.getvalue()
            return path.read_bytes()

    def lidarnn_frames(frames: list) -> list[bytes]:
        """PCD files as lidarnn writes frames: valid points, ring, column and stamp_ns fields,
        the grid in a header comment (read back as the sequence's grid)."""
        with tempfile.TemporaryDirectory() as tmp:
            for i, f in enumerate(frames):
                fields = {k: f[k] for k in ("intensity", "ring", "stamp_ns")}
                formats.write_pcd(Path(tmp) / f"{f['start_ns']}.pcd", f["xyz"], fields)
            stream = lidarnn.open(tmp)
            out = []
            for frame in stream:
                path = Path(tmp) / "frame.pcd"
                formats.write_frame(path, frame)
                out.append(path.read_bytes())
            return out

    laser, firing = by_order["laser"], by_order["firing"]
    seeds = {
        "kitti-laser-order": (0, [written(".bin", f, "") for f in laser]),
        "pcd-ring-time": (2, [written(".pcd", f, "ring time") for f in firing[:2]]),
        "pcd-no-ring": (1, [written(".pcd", f, "") for f in firing[:2]]),
        "ply-ring": (0, [written(".ply", f, "ring") for f in firing[:2]]),
        "npy-laser-order": (0, [written(".npy", f, "") for f in laser[:2]]),
        "pcd-nan-heavy": (0, [written(".pcd", f, "ring", nan_every=3) for f in firing[:2]]),
    }
    seeds["pcd-absolute-times"] = (0, [written(".pcd", f, "ring timestamp") for f in firing[:2]])
    seeds["pcd-lidarnn-frames"] = (2, lidarnn_frames(firing[:2]))
    cut = [written(".bin", f, "") for f in laser]
    cut[1] = cut[1][: len(cut[1]) // 2 + 5]  # not a whole number of points: costs that scan
    seeds["kitti-one-cut"] = (0, cut)
    # a KITTI odometry folder: times.txt, seconds from the first scan
    times = "".join(f"{(f['start_ns'] - laser[0]['start_ns']) * 1e-9:.6e}\n" for f in laser)
    seeds["kitti-times-txt"] = (0, seeds["kitti-laser-order"][1], times.encode())
    for name, (naming, blobs, *times_txt) in seeds.items():
        suffix = {"kitti": ".bin", "pcd": ".pcd", "ply": ".ply", "npy": ".npy"}[name.split("-")[0]]
        raw = sequence_input([(suffix, b) for b in blobs], naming, *times_txt)
        if len(raw) > SEQUENCE_MAX_BYTES:
            raise SystemExit(f"make_seeds: sequence seed {name} is {len(raw)} bytes")
        (d / f"{name}.bin").write_bytes(raw)


if __name__ == "__main__":
    sys.exit(main())
