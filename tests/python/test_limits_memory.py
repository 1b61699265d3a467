"""Issue E2, limits on memory: small inputs that used to make the process allocate gigabytes.

Each bomb runs in a fresh interpreter (its peak RSS read with os.wait4, under a 4 GiB address
space limit, except under a sanitizer, so that an unfixed build fails with MemoryError instead of
taking the machine) and
must stay under 1 GiB, with the right behaviour besides: a clear error naming the limit, or a
counted warning and the good data kept. The limits are documented in docs/frame_contract.md
("Limits")."""

from __future__ import annotations

import io
import json
import os
import resource
import struct
import subprocess
import sys
import textwrap
import zipfile
import zlib
from pathlib import Path

import numpy as np

import lidarnn
from conftest import real_file

GiB = 1 << 30
MiB = 1 << 20


# A sanitizer's runtime (make sanitize-python, make tsan) reserves terabytes of address space for
# its shadow memory at start: no address-space limit there, peak RSS is still measured.
SANITIZED = any(n in os.environ.get("LD_PRELOAD", "") for n in ("libasan", "libtsan"))


def _limits():  # in the child, before exec
    if not SANITIZED:
        resource.setrlimit(resource.RLIMIT_AS, (4 * GiB, 4 * GiB))
    resource.setrlimit(resource.RLIMIT_CPU, (60, 60))


def run_child(tmp_path: Path, code: str, **params) -> tuple[dict, int]:
    """Runs ``code`` (``params`` bound as globals, JSON-encoded) in a new interpreter; returns the
    JSON object it prints last and its peak RSS in bytes. A crash fails the test with its output."""
    script = tmp_path / "child.py"
    script.write_text(
        "import json\n"
        + "".join(f"{k} = json.loads({json.dumps(json.dumps(v))})\n" for k, v in params.items())
        + textwrap.dedent(code)
    )
    log = tmp_path / "child.log"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    with open(log, "wb") as out:
        p = subprocess.Popen(
            [sys.executable, str(script)],
            stdout=out,
            stderr=subprocess.STDOUT,
            preexec_fn=_limits,
            env=env,
            cwd=Path(__file__).resolve().parent,
        )
        _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    text = log.read_text(errors="replace")
    assert p.returncode == 0, f"child failed ({p.returncode}):\n{text[-4000:]}"
    return json.loads(text.strip().splitlines()[-1]), usage.ru_maxrss * 1024


# --- raw VLP-16 payloads whose azimuth jumps 179.90 deg per block ---------------------------


def crafted_vlp16(path: Path, packets: int = 2000) -> None:
    """The real einride payloads, each block's azimuth advanced 179.90 deg: no step the rpm
    estimator accepts, and a split crossed every other block."""
    rec = real_file("velodyne-vlp16-einride/recording.bin").read_bytes()
    out, az = bytearray(), 0
    for i in range(packets):
        p = bytearray(rec[(i % 1000) * 1206 : (i % 1000 + 1) * 1206])
        for b in range(12):
            struct.pack_into("<H", p, 100 * b + 2, az % 36000)
            az += 17990
        out += p
    path.write_bytes(bytes(out))


READ_ALL = """
import lidarnn
s = lidarnn.open(path, **options)
emitted_at, complete, firings = [], [], []
for f in s:
    emitted_at.append(s.stats()["packets"])  # source packets read when the frame came out
    complete.append(bool(f.meta["complete"]))
    firings.append(int(f.meta["firings"]))
print(json.dumps({"emitted_at": emitted_at, "complete": complete, "firings": firings,
                  "stats": s.stats()}))
"""


def test_vlp16_azimuth_bomb_frames_come_out_as_they_complete(tmp_path):
    path = tmp_path / "crafted.bin"
    crafted_vlp16(path)
    got, peak = run_child(tmp_path, READ_ALL, path=str(path), options={})
    st = got["stats"]
    assert peak < GiB, f"peak RSS {peak / MiB:.0f} MiB"
    # the rpm estimate gives up after 32 packets, counted, instead of buffering the file
    assert st["rpm_not_measured"] == 1
    assert st.get("calibration_wait_limit", 0) == 0
    assert got["emitted_at"][0] <= 33, got["emitted_at"][:5]
    # every frame is handed out before the next source packet is read past its own
    assert got["emitted_at"] == sorted(got["emitted_at"])
    assert len(got["complete"]) == st["frames"] > 10000
    # frames of a few firings never cover the revolution
    assert max(got["firings"]) < 50
    assert not any(got["complete"]) and st["complete_frames"] == 0


UDP_BOMB = """
import resource, socket, threading, time, lidarnn
payloads = open(path, "rb").read()
base_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
s = lidarnn.open(f"udp://127.0.0.1:{port}", sensor_address="127.0.0.1", timeout_s=1.0,
                 info_port=port + 1)

def send():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
        for i in range(0, len(payloads), 1206):
            out.sendto(payloads[i:i + 1206], ("127.0.0.1", port))
            if i % (50 * 1206) == 0:
                time.sleep(0.002)  # paced in bursts, so that the kernel drops none

t = threading.Thread(target=send)
t.start()
frames = sum(1 for _ in s)
t.join()
st = s.stats()
print(json.dumps({"frames": frames, "packets": st["packets"], "growth_kib":
                  resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base_kib,
                  "complete": st["complete_frames"]}))
"""


def test_vlp16_azimuth_bomb_over_live_udp_grows_memory_little(tmp_path):
    """The same crafted payloads sent over UDP from the allowed sensor_address: 1.2 MB in took
    4.46 GB in the receiver; now the receiver grows by under 64 MiB."""
    from ports import free_port_offset

    path = tmp_path / "crafted.bin"
    crafted_vlp16(path, packets=1000)
    port = 7000 + free_port_offset(11, 7000, 7001)
    got, _ = run_child(tmp_path, UDP_BOMB, path=str(path), port=port)
    assert got["packets"] > 900, got  # loopback: (almost) every datagram arrived
    assert got["frames"] > 1000 and got["complete"] == 0
    # a sanitizer's allocator keeps freed memory in quarantine (256 MiB): the bomb's 4.46 GB still shows
    bound = GiB if SANITIZED else 64 * MiB
    assert got["growth_kib"] * 1024 < bound, f"grew {got['growth_kib'] / 1024:.0f} MiB"


def test_real_vlp16_frames_unchanged_by_the_rpm_wait(tmp_path):
    """The untouched recording still measures its rpm (no warning) and gives its 12 whole
    revolutions, the first one as soon as it is complete."""
    s = lidarnn.open(real_file("velodyne-vlp16-einride/recording.bin"))
    frames, emitted_at = [], []
    for f in s:
        frames.append(f)
        emitted_at.append(s.stats()["packets"])
    st = s.stats()
    assert "rpm_not_measured" not in st and st["complete_frames"] == 12
    # frame 0 is partial; frame 1 (one revolution, ~76 packets at 600 rpm) follows it closely
    assert emitted_at[1] - emitted_at[0] < 100


def test_calibration_wait_is_bounded_in_bytes(tmp_path):
    """RS-16 packets without any DIFOP: the wait ends at calibration_wait_bytes (counted) and
    the frames come out from there on, one at a time."""
    import pcaptools as pt
    from lidarnn.sim import simulate
    from test_bad_input import is_msop, read_datagrams

    sim = tmp_path / "sim.pcap"
    simulate(sim, frames=3, seed=5, difop_period_s=0.05)
    nodifop = tmp_path / "nodifop.pcap"
    pt.write_pcap(nodifop, [d for d in read_datagrams(sim) if is_msop(d)])
    s = lidarnn.open(nodifop, calibration_wait_bytes=200_000)
    emitted_at = []
    for _ in s:
        emitted_at.append(s.stats()["packets"])
    st = s.stats()
    assert st["calibration_wait_limit"] == 1 and st["no_calibration_default_angles"] == 1
    # 200 kB hold about 150 RS-16 packets (1248 bytes and their bookkeeping): the frames they
    # hold come out then, not at the end of the capture (226 packets) as without the limit
    assert 140 < emitted_at[0] < 170 and emitted_at[-1] == st["data_packets"] == 226, emitted_at
    assert len(emitted_at) == st["frames"] >= 3


# --- organize(): rings x columns ----------------------------------------------------------

ORGANIZE = """
import numpy as np, lidarnn
rng = np.random.default_rng(7)
pts = rng.uniform(-20, 20, (1000, 3)).astype(np.float32)
out = {}
for n, columns in rings_columns:
    try:
        f = lidarnn.organize(pts, vertical_angles_deg=np.linspace(-15, 15, n), columns=columns)
        out[f"{n}x{columns}"] = list(f.shape)
    except lidarnn.Error as e:
        out[f"{n}x{columns}"] = str(e)
print(json.dumps(out))
"""


def test_organize_grid_is_checked_before_allocation(tmp_path):
    cases = [[10**4, 36000], [10**5, 36000], [10**5, None], [10**4, 800]]
    got, peak = run_child(tmp_path, ORGANIZE, rings_columns=cases)
    assert peak < GiB, f"peak RSS {peak / MiB:.0f} MiB"
    limit = lidarnn._core.organize_max_cells
    for key in ("10000x36000", "100000x36000"):
        assert f"exceeds the limit of {limit} cells" in got[key], got[key]
    # estimated columns stay within what the limit leaves for 10^5 rings
    shape = got["100000xNone"]
    assert isinstance(shape, list) and shape[0] * shape[1] <= limit, shape
    assert got["10000x800"] == [10**4, 800]  # 8 M cells: under the limit, allowed


# --- npz archives -------------------------------------------------------------------------

CHUNK = 1 << 20


def deflated_zeros(prefix: bytes, total: int) -> tuple[bytes, int]:
    """Raw deflate of ``prefix`` followed by zeros up to ``total`` bytes, and its CRC-32, made of
    one repeated block (a full flush resets the compressor, so equal chunks compress equally):
    a gigabyte costs a megabyte of file and a fraction of a second."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(prefix + bytes(CHUNK - len(prefix))) + c.flush(zlib.Z_FULL_FLUSH)
    middle = c.compress(bytes(CHUNK)) + c.flush(zlib.Z_FULL_FLUSH)
    chunks, rest = divmod(total - CHUNK, CHUNK)
    tail = c.compress(bytes(rest)) + c.flush()
    crc, zeros = zlib.crc32(prefix + bytes(CHUNK - len(prefix))), bytes(64 * CHUNK)
    left = total - CHUNK
    while left:
        crc = zlib.crc32(zeros[: min(left, len(zeros))], crc)
        left -= min(left, len(zeros))
    return head + middle * chunks + tail, crc


def npy_header(dtype: str, shape: tuple) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


def write_zip(path: Path, members: dict[str, tuple[bytes, int, int]]) -> None:
    """A zip of deflated members {name: (deflated bytes, crc32, uncompressed size)} (sizes under
    4 GiB: no zip64 records needed)."""
    out, central = bytearray(), bytearray()
    for name, (data, crc, size) in members.items():
        n = name.encode()
        offset = len(out)
        out += (
            struct.pack(
                "<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0x21, crc, len(data), size, len(n), 0
            )
            + n
            + data
        )
        central += (
            struct.pack(
                "<IHHHHHHIIIHHHHHII",
                0x02014B50,
                20,
                20,
                0,
                8,
                0,
                0x21,
                crc,
                len(data),
                size,
                len(n),
                0,
                0,
                0,
                0,
                0,
                offset,
            )
            + n
        )
    eocd = struct.pack(
        "<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), len(out), 0
    )
    path.write_bytes(bytes(out + central + eocd))


def small_member(array: np.ndarray) -> tuple[bytes, int, int]:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, allow_pickle=False)
    raw = buf.getvalue()
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    return c.compress(raw) + c.flush(), zlib.crc32(raw), len(raw)


def bomb_member(dtype: str, shape: tuple) -> tuple[bytes, int, int]:
    header = npy_header(dtype, shape)
    total = len(header) + int(np.prod(shape)) * np.dtype(dtype).itemsize
    data, crc = deflated_zeros(header, total)
    return data, crc, total


NPZ = """
import numpy as np, lidarnn
from lidarnn import formats
out = {}
for name, call in calls:
    try:
        r = getattr(formats, call)(path_of[name])
        out[name] = "ok " + (str(len(r[0])) if isinstance(r, tuple) else str(r.shape))
    except ValueError as e:
        out[name] = str(e)
print(json.dumps(out))
"""


def test_npz_members_are_checked_before_decompression(tmp_path):
    n = 100
    xyz = np.random.default_rng(3).uniform(-5, 5, (n, 3)).astype(np.float32)
    # 1.2 MB that expand to 1.2 GB: the xyz member itself
    big = tmp_path / "big.npz"
    write_zip(big, {"xyz.npy": bomb_member("<f4", (100_000_000, 3))})
    # a good cloud with a 1.5 GB member it does not need (not one value per point)
    unused = tmp_path / "unused.npz"
    write_zip(
        unused, {"xyz.npy": small_member(xyz), "junk.npy": bomb_member("|u1", (1_500_000_000,))}
    )
    # a frame npz with the same junk beside it: read, the junk never decompressed
    frame = lidarnn.organize(xyz, vertical_angles_deg=[-1.0, 0.0, 1.0], columns=90)
    good = tmp_path / "frame.npz"
    lidarnn.formats.write_frame(good, frame)
    members = {}
    with zipfile.ZipFile(good) as z:
        for name in z.namelist():
            members[name] = small_member(np.load(io.BytesIO(z.read(name))))
    members["junk.npy"] = bomb_member("|u1", (1_500_000_000,))
    framejunk = tmp_path / "framejunk.npz"
    write_zip(framejunk, members)
    # a header that declares more than its member holds
    raw = npy_header("<f4", (10**8, 3)) + bytes(12)
    liar = tmp_path / "liar.npz"
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    write_zip(liar, {"xyz.npy": (c.compress(raw) + c.flush(), zlib.crc32(raw), len(raw))})
    assert big.stat().st_size < 2 * MiB and unused.stat().st_size < 2 * MiB

    paths = {"big": str(big), "unused": str(unused), "framejunk": str(framejunk), "liar": str(liar)}
    calls = [
        ("big", "read_points"),
        ("unused", "read_points"),
        ("framejunk", "read_frame_npz"),
        ("liar", "read_points"),
    ]
    got, peak = run_child(tmp_path, NPZ, path_of=paths, calls=calls)
    assert peak < GiB, f"peak RSS {peak / MiB:.0f} MiB"
    limit = lidarnn.formats.MAX_ARRAY_BYTES
    assert "1200000000 bytes" in got["big"] and f"limit of {limit} bytes" in got["big"], got
    assert "'junk'" in got["unused"] and "not one value per point" in got["unused"], got
    assert got["framejunk"] == "ok (3, 90)", got
    assert "'xyz'" in got["liar"] and "declares 1200000000 bytes" in got["liar"], got


def test_npz_within_the_limit_reads_as_before(tmp_path):
    xyz = np.random.default_rng(4).uniform(-5, 5, (1000, 3)).astype(np.float32)
    np.savez_compressed(tmp_path / "p.npz", xyz=xyz, ring=np.arange(1000, dtype=np.uint16))
    got, fields = lidarnn.formats.read_points(tmp_path / "p.npz")
    assert np.array_equal(got, xyz) and np.array_equal(fields["ring"], np.arange(1000))


PCD = """
from lidarnn import formats
out = {}
for name, path in paths.items():
    try:
        out[name] = "ok %d" % len(formats.read_pcd(path)["x"])
    except ValueError as e:
        out[name] = str(e)
print(json.dumps(out))
"""


def test_pcd_declared_sizes_are_checked(tmp_path):
    """The same limit holds for PCD: binary_compressed data declaring more than it may hold, and
    ascii values too long to be numbers (numpy sizes its string table by the longest value: one
    word of 100,000 characters among 3,000 values made 1.2 GB of a 100 kB file)."""
    limit = lidarnn.formats.MAX_ARRAY_BYTES
    points = limit // 12 + 1
    head = (
        f"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {points}\n"
        f"HEIGHT 1\nPOINTS {points}\nDATA binary_compressed\n"
    ).encode()
    big = tmp_path / "big.pcd"
    big.write_bytes(head + struct.pack("<II", 4, points * 12) + bytes(4))
    ascii_head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1001\n"
        "HEIGHT 1\nPOINTS 1001\nDATA ascii\n"
    )
    long = tmp_path / "long.pcd"
    long.write_text(ascii_head + "1 2 3\n" * 1000 + "1 2 " + "3" * 100_000 + "\n")
    fine = tmp_path / "fine.pcd"
    fine.write_text(ascii_head + "1 2 3\n" * 1000 + "1 2 " + "3.25e-07" + "\n")
    got, peak = run_child(
        tmp_path, PCD, paths={"big": str(big), "long": str(long), "fine": str(fine)}
    )
    assert peak < GiB, f"peak RSS {peak / MiB:.0f} MiB"
    assert f"limit of {limit} bytes" in got["big"], got
    assert "a value of 100000 characters" in got["long"], got
    assert got["fine"] == "ok 1001"


# --- the frame cache ----------------------------------------------------------------------

CACHE = """
import numpy as np, lidarnn
from lidarnn.frame import Frame
rng = np.random.default_rng(5)
def frame(i):
    xyz = rng.uniform(-10, 10, (16, 1800, 3)).astype(np.float32)
    return Frame(xyz=xyz, valid=np.ones((16, 1800), bool), intensity=np.zeros((16, 1800), np.uint8),
                 stamp_ns=np.full((16, 1800), 10**9 + i * 10**8, np.int64), index=i)
out = {}
for budget in budgets:
    odom = lidarnn.Odometry(cache_bytes=budget, engine="brute", voxel_m=4.0, deskew=False)
    for i in range(3):
        odom.register(frame(i))
    out[str(budget)] = odom.cache_stats()
print(json.dumps(out))
"""


def test_cache_bookkeeping_does_not_grow_with_the_budget(tmp_path):
    budgets = [2**44, 2**62, 2**64 - 1]
    got, peak = run_child(tmp_path, CACHE, budgets=budgets)
    assert peak < GiB, f"peak RSS {peak / MiB:.0f} MiB"
    for b in budgets:
        st = got[str(b)]
        assert st["budget_bytes"] == b
        assert st["slots"] == min(b // st["slot_bytes"], 2**31 - 1)  # slot numbers are ints
        # what exists: the slots used (data and their records), not the budget's worth
        assert st["allocated_bytes"] <= 8 * st["slot_bytes"], st
