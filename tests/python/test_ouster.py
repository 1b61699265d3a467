"""Ouster packets: the decoder against ouster-sdk (the oracle) on the five shared captures, the
metadata layouts, the bad-input paths.

The oracle's arrays come from tests/python/ouster_oracle.py run in ouster-sdk's own venv
(``make ouster-oracle``, which ``make test-python`` runs first): ouster-sdk is never imported here.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

import lidarnn
from conftest import REPO, real_file
from pcaptools import read_pcap_datagrams, write_pcap, write_pcapng

CAPTURES = [
    "OS-0-32-U1_v2.2.0_1024x10",
    "OS-1-128_767798045_1024x10_20230712_120049",
    "OS-1-32-G_v2.1.1_1024x10",
    "OS-2-128-U1_v2.3.0_1024x10",
    "OS-2-32-U0_v2.0.0_1024x10",
]
ORACLE = Path(os.environ.get("LIDARNN_OUSTER_ORACLE", REPO / "build" / "ouster-oracle"))


def oracle(stem: str) -> dict:
    """ouster-sdk's frames of a capture, or skip (fail under CI=true) without them."""
    real_file(f"ouster-sdk-pcaps/{stem}.pcap")
    with np.load(oracle_file(f"{stem}.npz")) as a:
        return {k: a[k] for k in a.files}


def destaggered_cells(o: dict, k: int, altitudes: np.ndarray):
    """For frame k of the oracle: (row, column) of every (beam, measurement id) in lidarnn's
    layout (rows by elevation, ring 0 the lowest; columns destaggered) and the valid columns."""
    h, w = o[f"f{k}_range"].shape
    ring = np.empty(h, dtype=int)
    ring[np.argsort(altitudes, kind="stable")] = np.arange(h)
    shift = o["pixel_shift_by_row"]
    rows = np.broadcast_to(ring[:, None], (h, w))
    cols = (np.arange(w)[None, :] + shift[:, None]) % w
    return rows, cols, (o[f"f{k}_status"] & 1) != 0


def oracle_file(name: str) -> Path:
    path = ORACLE / name
    if not path.exists():
        if os.environ.get("CI") == "true":
            pytest.fail(f"ouster-sdk oracle missing under CI: {path} (make ouster-oracle)")
        pytest.skip(f"ouster-sdk oracle not found: {path} (run make ouster-oracle)")
    return path


def assert_frames_are_the_oracles(frames: list, o: dict, name: str) -> None:
    """Every point within 1 mm of XYZLut's, ranges, reflectivity, signal, near-IR and stamps
    exactly, each at its (ring, destaggered column); the cells no column reached empty."""
    assert len(frames) == int(o["frames"])
    for k, f in enumerate(frames):
        rows, cols, col_ok = destaggered_cells(o, k, o["beam_altitude_angles"])
        ok = np.broadcast_to(col_ok[None, :], rows.shape)
        r, c = rows[ok], cols[ok]
        for suffix, grid in (("", f), ("2", f.second)):
            if f"f{k}_range{suffix}" not in o:
                assert suffix == "" or grid is None
                continue
            rng = o[f"f{k}_range{suffix}"][ok]
            np.testing.assert_array_equal(grid.range_mm[r, c], rng)
            refl = o[f"f{k}_reflectivity{suffix}"][ok]
            np.testing.assert_array_equal(grid.intensity[r, c], refl)
            if f"f{k}_signal{suffix}" in o:
                np.testing.assert_array_equal(grid.signal[r, c], o[f"f{k}_signal{suffix}"][ok])
            hit = rng > 0
            np.testing.assert_array_equal(grid.valid[r, c], hit)
            ours = grid.xyz[r, c][hit].astype(np.float64)
            err_mm = np.abs(ours - o[f"f{k}_xyz{suffix}"][ok][hit]).max(initial=0) * 1000
            print(
                f"{name} frame {k} return {suffix or 1}: {hit.sum()} points, max |xyz - "
                f"XYZLut| {err_mm:.4f} mm"
            )
            assert err_mm < 1.0
        if f"f{k}_near_ir" in o:
            np.testing.assert_array_equal(f.near_ir[r, c], o[f"f{k}_near_ir"][ok])
        stamps = np.broadcast_to(o[f"f{k}_timestamp"][None, :], rows.shape)[ok]
        np.testing.assert_array_equal(f.stamp_ns[r, c], stamps)
        assert f.start_ns == stamps.min() and f.end_ns == stamps.max()
        reached = np.zeros(f.shape, dtype=bool)
        reached[r, c] = True
        assert not f.valid[~reached].any() and not f.stamp_ns[~reached].any()


@pytest.mark.parametrize("stem", CAPTURES)
def test_every_point_is_ouster_sdks(stem):
    o = oracle(stem)
    frames = list(lidarnn.open(real_file(f"ouster-sdk-pcaps/{stem}.pcap")))
    assert_frames_are_the_oracles(frames, o, stem)


def test_the_low_data_rate_profile_is_ouster_sdks():
    """RNG15_RFL8_NIR8 (no shared capture has it): the OS-2-128's frame written as such packets
    by ouster-sdk, read back by both (a raw payload file, the metadata given)."""
    real_file(f"ouster-sdk-pcaps/{CAPTURES[3]}.pcap")
    with np.load(oracle_file("low-data-rate.npz")) as a:
        o = {k: a[k] for k in a.files}
    s = lidarnn.open(ORACLE / "low-data-rate.bin", metadata=ORACLE / "low-data-rate.json")
    frames = list(s)
    assert frames[0].signal is None and frames[0].second is None
    assert_frames_are_the_oracles(frames, o, "RNG15_RFL8_NIR8")
    assert s.stats()["data_packets"] == 64


@pytest.mark.parametrize("stem", CAPTURES)
def test_rows_go_up_and_frames_say_what_they_hold(stem):
    path = real_file(f"ouster-sdk-pcaps/{stem}.pcap")
    meta = json.loads(path.with_suffix(".json").read_text())
    f = next(iter(lidarnn.open(path)))
    assert f.sensor == "ouster" and np.all(np.diff(f.vertical_deg) >= 0)
    beams = meta.get("beam_intrinsics", meta)["beam_altitude_angles"]
    assert f.rings == len(beams) and f.columns == 1024
    assert f.calibration["source"] == f"file:{path.with_suffix('.json')}"
    profile = meta.get("lidar_data_format", meta.get("data_format", {})).get(
        "udp_profile_lidar", "LEGACY"
    )
    assert (f.second is not None) == profile.endswith("_DUAL")
    assert (f.signal is not None) == ("SIG16" in profile or profile == "LEGACY")
    assert f.near_ir is not None


def test_metadata_given_beside_or_by_option_decodes_the_same(tmp_path):
    stem = CAPTURES[2]
    src = real_file(f"ouster-sdk-pcaps/{stem}.pcap")
    alone = tmp_path / "capture.pcap"
    alone.write_bytes(src.read_bytes())
    with pytest.raises(lidarnn.Error, match="metadata"):
        list(lidarnn.open(alone, sensor="ouster"))
    assert list(lidarnn.open(alone)) == []  # not recognised without its metadata
    given = next(iter(lidarnn.open(alone, metadata=src.with_suffix(".json"))))
    beside = next(iter(lidarnn.open(src)))
    np.testing.assert_array_equal(given.range_mm, beside.range_mm)


def test_raw_payloads_decode_as_the_capture(tmp_path):
    stem = CAPTURES[3]
    src = real_file(f"ouster-sdk-pcaps/{stem}.pcap")
    raw = tmp_path / "lidar.bin"
    raw.write_bytes(b"".join(d.payload for d in read_pcap_datagrams(src) if d.dst_port == 7502))
    f = next(iter(lidarnn.open(raw, metadata=src.with_suffix(".json"))))
    g = next(iter(lidarnn.open(src)))
    np.testing.assert_array_equal(f.range_mm, g.range_mm)
    np.testing.assert_array_equal(f.xyz, g.xyz)


# ---- bad input ----


def write_meta(tmp_path, edit) -> Path:
    src = real_file(f"ouster-sdk-pcaps/{CAPTURES[3]}.json")
    meta = json.loads(src.read_text())
    edit(meta)
    out = tmp_path / "meta.json"
    out.write_text(json.dumps(meta))
    return out


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda m: m.pop("beam_altitude_angles"), "not Ouster sensor metadata"),
        (lambda m: m.pop("lidar_to_sensor_transform"), "'lidar_to_sensor_transform' is missing"),
        (lambda m: m["data_format"].pop("pixel_shift_by_row"), "data_format.pixel_shift_by_row"),
        (lambda m: m["beam_azimuth_angles"].pop(), "beam_azimuth_angles' has 127 entries"),
        (
            lambda m: m["data_format"].update(udp_profile_lidar="RNG19_RFL8_SIG16_NIR16_RGB16"),
            "profile 'RNG19_RFL8_SIG16_NIR16_RGB16' is not decoded",
        ),
        (lambda m: m["data_format"].update(columns_per_frame="many"), "columns_per_frame"),
    ],
)
def test_bad_metadata_names_the_file_and_field(tmp_path, edit, match):
    meta = write_meta(tmp_path, edit)
    pcap = real_file(f"ouster-sdk-pcaps/{CAPTURES[3]}.pcap")
    with pytest.raises(lidarnn.Error, match=match) as e:
        list(lidarnn.open(pcap, metadata=meta))
    assert str(meta) in str(e.value)


def test_a_json_that_is_not_json_or_not_ouster(tmp_path):
    pcap = real_file(f"ouster-sdk-pcaps/{CAPTURES[3]}.pcap")
    for text, match in (("{not json", "not JSON"), ('{"a": [1, 2]}', "not Ouster sensor metadata")):
        p = tmp_path / "m.json"
        p.write_text(text)
        with pytest.raises(lidarnn.Error, match=match):
            lidarnn.open(pcap, metadata=p)
    with pytest.raises(lidarnn.Error, match="cannot open Ouster metadata"):
        lidarnn.open(pcap, metadata=tmp_path / "absent.json")
    with pytest.raises(lidarnn.Error, match="sensor 'rs16' takes none"):
        lidarnn.open(pcap, sensor="rs16", metadata=p)


def test_metadata_of_another_sensor_is_counted_with_a_hint(tmp_path):
    """The OS-2-128's metadata for the OS-1-32's packets: no frame, every packet counted."""
    pcap = real_file(f"ouster-sdk-pcaps/{CAPTURES[2]}.pcap")
    s = lidarnn.open(pcap, metadata=pcap.parent / f"{CAPTURES[3]}.json")
    assert list(s) == []
    st = s.stats()
    assert st["ouster_packet_size_mismatch"] == 64 == st["malformed"]
    assert st["ouster_packets_fit_LEGACY_32_beams_16_columns"] == 64


# ---- captures rewritten: packets dropped, reordered, cut, doubled, foreign ones added ----

OS2_128 = CAPTURES[3]  # RNG19_RFL8_SIG16_NIR16: 32-byte packet header, 12-byte column headers
COLUMN_BYTES = 12 + 128 * 12


def rewritten(tmp_path, edit, stem: str = OS2_128) -> Path:
    """The capture with its lidar datagrams passed through `edit` (a list in, a list out),
    written with its metadata beside it."""
    src = real_file(f"ouster-sdk-pcaps/{stem}.pcap")
    grams = read_pcap_datagrams(src)
    lidar = [d for d in grams if d.dst_port == 7502]
    out = tmp_path / f"{stem}.pcap"
    write_pcap(out, edit(lidar) + [d for d in grams if d.dst_port != 7502])
    (tmp_path / f"{stem}.json").write_bytes(src.with_suffix(".json").read_bytes())
    return out


def decoded(path: Path):
    s = lidarnn.open(path)
    frames = list(s)
    return frames, s.stats()


@pytest.fixture(scope="module")
def whole():
    frames, _ = decoded(real_file(f"ouster-sdk-pcaps/{OS2_128}.pcap"))
    return frames[0]


def packet_cells(frame, packets) -> np.ndarray:
    """(rings, columns) True at the cells the given packets' columns fill (destaggered)."""
    meta = json.loads(real_file(f"ouster-sdk-pcaps/{OS2_128}.json").read_text())
    shift = np.asarray(meta["data_format"]["pixel_shift_by_row"])
    mids = np.concatenate([np.arange(16 * p, 16 * p + 16) for p in packets])
    cells = np.zeros(frame.shape, dtype=bool)
    for beam in range(frame.rings):
        cells[np.flatnonzero(frame.channel_of_ring == beam)[0], (mids + shift[beam]) % 1024] = True
    return cells


def test_missing_packets_leave_their_cells_empty_and_shift_nothing(tmp_path, whole):
    frames, st = decoded(rewritten(tmp_path, lambda ds: ds[:10] + ds[12:]))
    f = frames[0]
    gone = packet_cells(f, [10, 11])
    assert not f.valid[gone].any() and not f.stamp_ns[gone].any()
    np.testing.assert_array_equal(f.range_mm[~gone], whole.range_mm[~gone])
    np.testing.assert_array_equal(f.xyz[~gone], whole.xyz[~gone])
    assert st["gap_firings"] == 32 and st["dropped"] == 2


def test_reordered_and_doubled_packets_change_nothing(tmp_path, whole):
    def edit(ds):
        return ds[:20] + [ds[21], ds[20], ds[21]] + ds[22:]

    frames, st = decoded(rewritten(tmp_path, edit))
    np.testing.assert_array_equal(frames[0].range_mm, whole.range_mm)
    np.testing.assert_array_equal(frames[0].stamp_ns, whole.stamp_ns)
    assert st["reordered_firings"] == 16 and st["duplicate_firings"] == 16
    assert st["gap_firings"] == 0


def test_a_cut_packet_keeps_its_whole_columns(tmp_path, whole):
    def edit(ds):
        cut = ds[30].payload[: 32 + 5 * COLUMN_BYTES + 100]  # 5 whole columns and a piece
        return ds[:30] + [dataclasses.replace(ds[30], payload=cut)] + ds[31:]

    frames, st = decoded(rewritten(tmp_path, edit))
    f = frames[0]
    kept = np.zeros(f.shape, dtype=bool)
    meta = json.loads(real_file(f"ouster-sdk-pcaps/{OS2_128}.json").read_text())
    shift = np.asarray(meta["data_format"]["pixel_shift_by_row"])
    for beam in range(f.rings):
        kept[
            np.flatnonzero(f.channel_of_ring == beam)[0], (480 + np.arange(5) + shift[beam]) % 1024
        ] = True
    lost = packet_cells(f, [30]) & ~kept
    np.testing.assert_array_equal(f.range_mm[kept], whole.range_mm[kept])
    assert not f.stamp_ns[lost].any()
    assert st["ouster_truncated_packets"] == 1 and st["gap_firings"] == 11


def test_foreign_traffic_on_the_lidar_port_is_counted(tmp_path, whole):
    rng = np.random.default_rng(5)

    def edit(ds):
        junk = [
            dataclasses.replace(ds[0], payload=rng.integers(0, 256, n, dtype=np.uint8).tobytes())
            for n in (100, 1206, 1248, 30000)
        ]
        return ds[:5] + junk + ds[5:]

    frames, st = decoded(rewritten(tmp_path, edit))
    np.testing.assert_array_equal(frames[0].range_mm, whole.range_mm)
    assert st["ouster_packet_size_mismatch"] == 4 and st["malformed"] == 4


def test_a_bad_packet_type_or_measurement_id_is_counted(tmp_path, whole):
    def edit(ds):
        bad_type = bytearray(ds[3].payload)
        bad_type[0] = 7
        bad_mid = bytearray(ds[4].payload)
        bad_mid[32 + 8 : 32 + 10] = (5000).to_bytes(2, "little")  # its first column's id
        return (
            ds[:3]
            + [
                dataclasses.replace(ds[3], payload=bytes(bad_type)),
                dataclasses.replace(ds[4], payload=bytes(bad_mid)),
            ]
            + ds[5:]
        )

    frames, st = decoded(rewritten(tmp_path, edit))
    assert st["ouster_bad_packet_type"] == 1 and st["ouster_bad_measurement_id"] == 1
    keep = ~packet_cells(frames[0], [3, 4])
    np.testing.assert_array_equal(frames[0].range_mm[keep], whole.range_mm[keep])


# ---- several frames: the same revolution again and again (the sensor stood still) ----


def repeated(tmp_path, copies: int, stem: str = OS2_128) -> Path:
    """The capture's one frame `copies` times, frame ids and column times advanced by one
    revolution (100 ms) each time."""

    def edit(ds):
        out = []
        for k in range(copies):
            for d in ds:
                p = bytearray(d.payload)
                p[2:4] = ((int.from_bytes(p[2:4], "little") + k) & 0xFFFF).to_bytes(2, "little")
                for c in range(16):
                    at = 32 + c * COLUMN_BYTES
                    ts = int.from_bytes(p[at : at + 8], "little") + k * 100_000_000
                    p[at : at + 8] = ts.to_bytes(8, "little")
                out.append(
                    dataclasses.replace(d, payload=bytes(p), stamp_ns=d.stamp_ns + k * 10**8)
                )
        return out

    return rewritten(tmp_path, edit, stem)


@pytest.mark.parametrize("engine", ["exact", "kdtree", "paper"])
def test_frames_of_131072_cells_go_through_the_odometry(tmp_path, whole, engine):
    from lidarnn.odometry import Odometry

    frames, st = decoded(repeated(tmp_path, 3))
    assert len(frames) == 3 and st["complete_frames"] == 3
    for f in frames:
        np.testing.assert_array_equal(f.range_mm, whole.range_mm)
    moved = dataclasses.replace(frames[2], xyz=frames[2].xyz + np.float32([0.2, -0.1, 0.0]))
    odo = Odometry(engine=engine, deskew=False)  # a frame shifted whole, not a sweep's motion
    poses = [odo.register(f) for f in (frames[0], frames[1], moved)]
    # the paper's engine searches a window of the scan order, not every point (docs/nn.md)
    tol_m = 2e-3 if engine == "paper" else 1e-4
    np.testing.assert_allclose(poses[1], np.eye(4), atol=tol_m)
    # every point moved by +0.2, -0.1 m: the sensor by the opposite
    np.testing.assert_allclose(poses[2][:3, 3], [-0.2, 0.1, 0.0], atol=2e-3 + tol_m)
    assert odo.cache_stats()["written"] >= 3


def test_the_hardware_twin_says_what_it_cannot_take(whole):
    from lidarnn.hw import hw_frame

    with pytest.raises(ValueError, match="Ouster"):
        hw_frame(whole)


def test_the_hardware_twin_addresses_65536_cells_at_most():
    from lidarnn.hw import hw_frame

    shape = (128, 1024)  # an OS-x-128's grid, from any sensor
    f = lidarnn.Frame(
        xyz=np.zeros((*shape, 3), np.float32),
        valid=np.zeros(shape, bool),
        intensity=np.zeros(shape, np.uint8),
        stamp_ns=np.zeros(shape, np.int64),
        sensor="rs16",
        raw_distance=np.zeros(shape, np.uint16),
        azimuth_cdeg=np.zeros(shape, np.uint16),
        calibration={"vertical_deg": [0.0] * 128},
    )
    with pytest.raises(ValueError, match="131,072 cells; the array addresses 65,536"):
        hw_frame(f)


# ---- the other sources: pcapng, live UDP ----


def test_pcapng_decodes_as_the_pcap(tmp_path, whole):
    src = real_file(f"ouster-sdk-pcaps/{OS2_128}.pcap")
    ng = tmp_path / "capture.pcapng"
    write_pcapng(ng, read_pcap_datagrams(src))
    f = next(iter(lidarnn.open(ng, metadata=src.with_suffix(".json"))))
    np.testing.assert_array_equal(f.range_mm, whole.range_mm)
    np.testing.assert_array_equal(f.xyz, whole.xyz)


def test_live_udp_decodes_as_the_file(tmp_path):
    import threading

    from lidarnn import _core
    from ports import free_port_offset

    capture = repeated(tmp_path, 2)  # two frames: the first closes when the second begins
    ref = list(lidarnn.open(capture))
    off = free_port_offset(11, 7502, 7503)
    stream = lidarnn.open(
        f"udp://127.0.0.1:{7502 + off}",
        info_port=7503 + off,
        metadata=capture.with_suffix(".json"),
        timeout_s=1.5,
    )
    sent = {}
    t = threading.Thread(
        target=lambda: sent.update(n=_core.replay_udp(str(capture), "127.0.0.1", 1.0, off, "")[0])
    )
    t.start()
    frames = list(stream)
    t.join()
    st = stream.stats()
    assert st["packets"] == sent["n"] and st["info_packets"] == 10  # IMU packets: counted
    assert st["udp_oversize"] == 0
    assert len(frames) == len(ref) == 2
    for a, b in zip(frames, ref):
        np.testing.assert_array_equal(a.range_mm, b.range_mm)
        np.testing.assert_array_equal(a.stamp_ns, b.stamp_ns)


# ---- the command line ----


def test_cli_info_decode_and_metadata_flag(tmp_path, whole):
    import subprocess
    import sys

    def cli(*args, rc=0):
        r = subprocess.run(
            [sys.executable, "-m", "lidarnn", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == rc, r.stderr
        return r.stdout if rc == 0 else r.stderr

    src = real_file(f"ouster-sdk-pcaps/{OS2_128}.pcap")
    d = json.loads(cli("info", src, "--json"))
    assert d["sensor"] == "ouster" and d["columns"] == 1024 and d["rpm"] == 600
    assert d["points"] == whole.num_valid and d["calibration"].endswith(".json")
    alone = tmp_path / "alone.pcap"
    alone.write_bytes(src.read_bytes())
    err = cli("info", alone, rc=2)  # what a capture without its metadata says
    assert "7502 (64)" in err and "--metadata FILE.json" in err
    d = json.loads(cli("info", alone, "--metadata", src.with_suffix(".json"), "--json"))
    assert d["points"] == whole.num_valid
    cli("decode", src, "-o", tmp_path / "out", "--format", "npz")
    (npz,) = (tmp_path / "out").glob("frame_*.npz")
    with np.load(npz) as a:
        assert a["xyz"].shape == (128, 1024, 3)


def test_capture_time_is_the_packets_plus_the_column_offsets(whole):
    src = real_file(f"ouster-sdk-pcaps/{OS2_128}.pcap")
    f = next(iter(lidarnn.open(src, time_source="capture")))
    first = min(d.stamp_ns for d in read_pcap_datagrams(src) if d.dst_port == 7502)
    assert f.stamp_source == "capture" and f.start_ns == first
    # within a packet the columns keep the sensor's spacing
    sensor_ts = whole.stamp_ns[whole.stamp_ns > 0]
    assert f.end_ns - f.start_ns == pytest.approx(sensor_ts.max() - sensor_ts.min(), rel=0.05)
