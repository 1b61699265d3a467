"""Facts the RS-16 shares with the real RoboSense Helios-16P capture (the only real RoboSense
stream here): packet length, block flags every 100 bytes from offset 42, big-endian 0.01 deg
azimuths advancing clockwise, the DIFOP header and tail, the temperature packing."""

from __future__ import annotations

import struct

import numpy as np

from conftest import real_file


def payloads(path):
    data = path.read_bytes()
    magic = struct.unpack_from("<I", data)[0]
    assert magic in (0xA1B2C3D4, 0xA1B23C4D)
    off, out = 24, []
    while off + 16 <= len(data):
        _, _, incl, _ = struct.unpack_from("<IIII", data, off)
        rec = data[off + 16 : off + 16 + incl]
        off += 16 + incl
        out.append((struct.unpack_from("!H", rec, 36)[0], rec[42:]))
    return out


def test_helios_packets_have_the_shared_layout():
    pk = payloads(real_file("robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap"))
    msop = [p for port, p in pk if port == 6699]
    difop = [(i, p) for i, (port, p) in enumerate(pk) if port == 7788]
    assert len(msop) == 750 and len(difop) == 1
    assert difop[0][0] == 543  # index 543 of 751 (0-based, as MANIFEST.md counts): late
    d = difop[0][1]
    assert len(d) == 1248 and d[:8] == bytes.fromhex("A5FF005A11115555") and d[-2:] == b"\x0f\xf0"
    steps = []
    for p in msop:
        assert len(p) == 1248 and p[:4] == bytes.fromhex("55AA055A")
        az = []
        for b in range(12):
            o = 42 + 100 * b
            assert p[o : o + 2] == b"\xff\xee"
            az.append(struct.unpack_from("!H", p, o + 2)[0])  # big-endian
        assert max(az) < 36000
        steps += [(a1 - a0) % 36000 for a0, a1 in zip(az, az[1:])]
        # temperature (sign-magnitude, 1/16 deg) is plausible for an indoor unit
        v = ((p[39] & 0x7F) << 5) | (p[38] >> 3)
        assert 0 < v * 0.0625 < 80
    # azimuth grows (clockwise rotation) by ~0.2 deg per block at 10 Hz: 2 firings of 0.1 deg
    assert np.median(steps) == 20
    assert np.mean(np.array(steps) <= 25) > 0.99
