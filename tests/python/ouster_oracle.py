"""ouster-sdk's decoding of the shared Ouster captures, the oracle of test_ouster.py.

Run by the Python of its own venv (``make ouster-oracle``: ouster-sdk pins versions of rosbags
and nanobind that lidarnn's venv cannot share): for every capture of
``$LIDARNN_DATA/ouster-sdk-pcaps`` (default ``../shared/data``) with its JSON beside it, it reads
the frames with ouster-sdk's own pcap reader and writes ``OUT/<stem>.npz``: per frame the
column headers, the fields (staggered, beam order, as ouster-sdk keeps them) and the x y z of
``XYZLut(info)`` (sensor frame, metres). Captures whose .npz is newer than the capture, its
JSON and this script are skipped. Absent data: a message, nothing written, exit 0 (the tests
skip, or fail under CI=true).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def data_dir() -> Path:
    return (
        Path(os.environ.get("LIDARNN_DATA", REPO.parent / "shared" / "data")) / "ouster-sdk-pcaps"
    )


def fields_of(frame, xyzlut) -> dict:
    """One frame's arrays; a second return's fields end in 2."""
    out = {
        "frame_id": np.array(frame.frame_id),
        "measurement_id": np.asarray(frame.measurement_id),
        "status": np.asarray(frame.status),
        "timestamp": np.asarray(frame.timestamp),
    }
    for name in frame.fields:
        if name.startswith(("RANGE", "REFLECTIVITY", "SIGNAL", "NEAR_IR")):
            out[name.lower()] = np.asarray(frame.field(name))
    out["xyz"] = xyzlut(frame.field("RANGE"))
    if "RANGE2" in frame.fields:
        out["xyz2"] = xyzlut(frame.field("RANGE2"))
    return out


def dump(pcap: Path, meta: Path, out: Path) -> int:
    import ouster.sdk
    from ouster.sdk import core, open_source

    info = core.SensorInfo(meta.read_text())
    xyzlut = core.XYZLut(info)  # sensor frame, the default
    arrays = {
        "sdk_version": np.array(
            ouster.sdk.__version__ if hasattr(ouster.sdk, "__version__") else ""
        ),
        "pixel_shift_by_row": np.asarray(info.format.pixel_shift_by_row),
        "beam_altitude_angles": np.asarray(info.beam_altitude_angles),
    }
    n = 0
    for frames in open_source(str(pcap), meta=[str(meta)]):
        for k, v in fields_of(frames[0], xyzlut).items():
            arrays[f"f{n}_{k}"] = v
        n += 1
    arrays["frames"] = np.array(n)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)
    return n


#: Profiles no shared capture has: (name, source capture, profile). ouster-sdk writes the source's
#: first frame as packets of the profile (frame_to_packets) and decodes them back; the test
#: decodes the same packets (OUT/<name>.bin, raw payloads, with OUT/<name>.json).
REPROFILED = [("low-data-rate", "OS-2-128-U1_v2.3.0_1024x10", "RNG15_RFL8_NIR8")]


def reprofile(pcap: Path, profile: str, out: Path) -> int:
    """The first frame of `pcap` as packets of `profile`, ouster-sdk's decoding of them."""
    import json

    from ouster.sdk import core, open_source

    meta = json.loads(pcap.with_suffix(".json").read_text())
    fmt = meta.get("lidar_data_format", meta.get("data_format"))
    fmt["udp_profile_lidar"] = profile
    if "config_params" in meta:
        meta["config_params"]["udp_profile_lidar"] = profile
    info = core.SensorInfo(json.dumps(meta))
    src = next(iter(open_source(str(pcap), meta=[str(pcap.with_suffix(".json"))])))[0]
    frame = core.LidarFrame(info)
    for name in frame.fields:
        if name in src.fields:
            frame.field(name)[:] = src.field(name)
    frame.measurement_id[:] = src.measurement_id
    frame.timestamp[:] = src.timestamp
    frame.status[:] = src.status
    frame.frame_id = src.frame_id
    packets = core.frame_to_packets(frame, core.PacketFormat(info), 0, 0)
    lidar = [p for p in packets if isinstance(p, core.LidarPacket)]
    out.with_suffix(".json").write_text(json.dumps(meta))
    out.with_suffix(".bin").write_bytes(b"".join(bytes(p.buf) for p in lidar))
    batcher, decoded = core.FrameBatcher(info), core.LidarFrame(info)
    for p in lidar:
        batcher.batch(p, decoded)
    arrays = {
        "pixel_shift_by_row": np.asarray(info.format.pixel_shift_by_row),
        "beam_altitude_angles": np.asarray(info.beam_altitude_angles),
        "frames": np.array(1),
    }
    arrays.update({f"f0_{k}": v for k, v in fields_of(decoded, core.XYZLut(info)).items()})
    np.savez_compressed(out.with_suffix(".npz"), **arrays)
    return len(lidar)


def main(argv: list[str]) -> int:
    out_dir = Path(argv[1]) if len(argv) > 1 else REPO / "build" / "ouster-oracle"
    src = data_dir()
    if not src.is_dir():
        print(f"ouster_oracle: {src} not found: no oracle written (the tests skip)")
        return 0
    script_mtime = Path(__file__).stat().st_mtime
    for pcap in sorted(src.glob("*.pcap")):
        meta = pcap.with_suffix(".json")
        out = out_dir / (pcap.stem + ".npz")
        newest = max(script_mtime, pcap.stat().st_mtime, meta.stat().st_mtime)
        if out.exists() and out.stat().st_mtime > newest:
            continue
        n = dump(pcap, meta, out)
        print(f"ouster_oracle: {pcap.name}: {n} frame(s) -> {out}")
    for name, stem, profile in REPROFILED:
        out = out_dir / name
        if (
            not out.with_suffix(".npz").exists()
            or out.with_suffix(".npz").stat().st_mtime < script_mtime
        ):
            n = reprofile(src / f"{stem}.pcap", profile, out)
            print(f"ouster_oracle: {stem} as {profile}: {n} packets -> {out}.bin, .json, .npz")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
