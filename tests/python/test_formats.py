"""lidarnn.formats: PCD / PLY / KITTI / npz writers and readers, on synthetic and real files."""

import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from lidarnn import Frame
from lidarnn import formats as F


from conftest import real_file as data_file  # skips locally, fails under CI


def cloud(n=200, seed=1):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-50, 50, (n, 3)).astype(np.float32)
    xyz[3] = np.nan  # invalid points must survive
    fields = {
        "intensity": rng.integers(0, 256, n).astype(np.uint8),
        "ring": rng.integers(0, 32, n).astype(np.uint16),
        "t": rng.uniform(0, 0.1, n),
        "stamp": (np.uint64(2**63) + rng.integers(0, 10**9, n).astype(np.uint64)),
        "offset": rng.integers(-300, 300, n).astype(np.int16),
        "normal": rng.normal(size=(n, 3)).astype(np.float32),
    }
    return xyz, fields


def assert_fields_equal(got: dict, want: dict):
    assert list(got) == list(want)
    for k in want:
        assert got[k].dtype == want[k].dtype, k
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)


# --- PCD ------------------------------------------------------------------------------------


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_pcd_round_trip(tmp_path, binary):
    xyz, fields = cloud()
    path = tmp_path / "c.pcd"
    F.write_pcd(path, xyz, fields, binary=binary)
    header = path.read_bytes().split(b"DATA")[0].decode()
    assert "FIELDS x y z intensity ring t stamp offset normal" in header
    assert "SIZE 4 4 4 1 2 8 8 2 4" in header and "TYPE F F F U U F U I F" in header
    assert "COUNT 1 1 1 1 1 1 1 1 3" in header and "POINTS 200" in header
    got = F.read_pcd(path)
    assert_fields_equal(got, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], **fields})
    pts, rest = F.read_points(path)
    np.testing.assert_array_equal(pts, xyz)
    assert list(rest) == list(fields)


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_pcd_empty_and_float64(tmp_path, binary):
    F.write_pcd(tmp_path / "e.pcd", np.zeros((0, 3), np.float32), binary=binary)
    assert all(len(v) == 0 for v in F.read_pcd(tmp_path / "e.pcd").values())
    xyz = np.array([[1e6 + 0.125, -2.5, 1 / 3]])
    F.write_pcd(tmp_path / "d.pcd", xyz, binary=binary)
    got = F.read_pcd(tmp_path / "d.pcd")
    assert got["x"].dtype == np.float64 and got["x"][0] == xyz[0, 0] and got["z"][0] == 1 / 3


def lzf_compress(data: bytes) -> bytes:
    """Greedy LZF (liblzf format) so the reader meets literals, short, long and overlapping
    back references."""
    out, lit, table, i, n = bytearray(), bytearray(), {}, 0, len(data)

    def flush():
        while lit:
            out.append(min(len(lit), 32) - 1)
            out.extend(lit[:32])
            del lit[:32]

    while i < n:
        key = data[i : i + 3]
        ref = table.get(key) if len(key) == 3 else None
        if len(key) == 3:
            table[key] = i
        if ref is not None and i - ref - 1 < 8192:
            length, most = 3, min(264, n - i)
            while length < most and data[ref + length] == data[i + length]:
                length += 1
            flush()
            off, code = i - ref - 1, length - 2
            if code < 7:
                out.append((code << 5) | (off >> 8))
            else:
                out += bytes([(7 << 5) | (off >> 8), code - 7])
            out.append(off & 0xFF)
            i += length
        else:
            lit.append(data[i])
            i += 1
    flush()
    return bytes(out)


def compressed_pcd(columns: dict, pad=True) -> bytes:
    """A binary_compressed PCD as PCL writes it: column-major, LZF, "_" padding field."""
    names = list(columns) + (["_"] if pad else [])
    n = len(next(iter(columns.values())))
    if pad:
        columns = {**columns, "_": np.zeros(n, np.uint8)}
    codes = {
        np.dtype(np.float32): ("F", 4),
        np.dtype(np.uint8): ("U", 1),
        np.dtype(np.uint16): ("U", 2),
        np.dtype(np.float64): ("F", 8),
    }
    raw = b"".join(
        np.ascontiguousarray(columns[k]).astype(columns[k].dtype.newbyteorder("<")).tobytes()
        for k in names
    )
    packed = lzf_compress(raw)
    header = (
        f"VERSION 0.7\nFIELDS {' '.join(names)}\n"
        f"SIZE {' '.join(str(codes[columns[k].dtype][1]) for k in names)}\n"
        f"TYPE {' '.join(codes[columns[k].dtype][0] for k in names)}\n"
        f"COUNT {' '.join('1' for _ in names)}\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\n"
        f"DATA binary_compressed\n"
    ).encode()
    return header + struct.pack("<II", len(packed), len(raw)) + packed


def test_pcd_binary_compressed(tmp_path):
    rng = np.random.default_rng(2)
    n = 3000
    ring = np.tile(np.arange(16, dtype=np.uint16), n // 16 + 1)[:n]  # repetitive: long refs
    cols = {
        "x": rng.normal(size=n).astype(np.float32),
        "y": np.zeros(n, np.float32),
        "z": np.repeat(np.float32(1.5), n),
        "ring": ring,
        "intensity": rng.integers(0, 4, n).astype(np.uint8),
        "t": np.linspace(0, 0.1, n),
    }
    blob = compressed_pcd(cols)
    assert len(blob) < n * 23 // 2  # it did compress
    (tmp_path / "c.pcd").write_bytes(blob)
    assert_fields_equal(F.read_pcd(tmp_path / "c.pcd"), cols)


def test_lzf_overlapping_and_extended_references():
    # "ab", then a 20-byte copy from 2 back (overlapping: "abab..."), then literal "Z".
    src = bytes([1]) + b"ab" + bytes([(7 << 5) | 0, 20 - 2 - 7, 1]) + bytes([0]) + b"Z"
    assert F._lzf_decompress("mem", src, 23) == b"ab" * 11 + b"Z"
    with pytest.raises(ValueError, match="before the start"):
        F._lzf_decompress("mem", bytes([0x20, 5]), 3)
    with pytest.raises(ValueError, match="literal run past the end"):
        F._lzf_decompress("mem", bytes([5]) + b"ab", 6)
    with pytest.raises(ValueError, match="inflates to 2 bytes"):
        F._lzf_decompress("mem", bytes([1]) + b"ab", 4)


def test_pcd_organized_height_reads_flat(tmp_path):
    text = (
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 3\nDATA ascii\n"
        + "".join(f"{i} {i} nan\n" for i in range(6))
    )
    (tmp_path / "o.pcd").write_text(text)  # no COUNT, no POINTS: defaults
    got = F.read_pcd(tmp_path / "o.pcd")
    np.testing.assert_array_equal(got["x"], np.arange(6, dtype=np.float32))
    assert np.isnan(got["z"]).all()


GOOD_HEADER = (
    "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n"
)


@pytest.mark.parametrize(
    "blob, message",
    [
        (GOOD_HEADER.encode(), "no DATA line"),
        (
            GOOD_HEADER.replace("TYPE F F F", "TYPE F F X").encode()
            + b"DATA ascii\n1 2 3\n4 5 6\n",
            "unknown TYPE X SIZE 4",
        ),
        (
            GOOD_HEADER.replace("SIZE 4 4 4", "SIZE 4 4").encode() + b"DATA ascii\n",
            "lengths differ",
        ),
        (
            GOOD_HEADER.replace("WIDTH 2", "WIDTH two").encode() + b"DATA ascii\n",
            "must be integers",
        ),
        (
            GOOD_HEADER.replace("POINTS 2", "POINTS 3").encode() + b"DATA ascii\n",
            "POINTS 3 != WIDTH 2",
        ),
        (GOOD_HEADER.replace("FIELDS x y z\n", "").encode() + b"DATA ascii\n", "no FIELDS line"),
        (
            GOOD_HEADER.encode() + b"DATA binary\n" + bytes(20),
            "truncated: 20 bytes, 2 points need 24",
        ),
        (GOOD_HEADER.encode() + b"DATA ascii\n1 2 3\n", "1 rows, POINTS says 2"),
        (GOOD_HEADER.encode() + b"DATA ascii\n1 2 3\n4 5\n", "row 1 has 2 values, expected 3"),
        (
            GOOD_HEADER.encode() + b"DATA ascii\n1 2 3\n4 5 six\n",
            "field 'z' has values that are not",
        ),
        (GOOD_HEADER.encode() + b"DATA lzma\n", "DATA 'lzma' is not"),
        (
            GOOD_HEADER.encode() + b"DATA binary_compressed\n" + struct.pack("<II", 4, 24) + b"ab",
            "binary_compressed data truncated",
        ),
        (
            GOOD_HEADER.encode()
            + b"DATA binary_compressed\n"
            + struct.pack("<II", 4, 99)
            + bytes(4),
            "declares 99 bytes, 2 points need 24",
        ),
        (
            GOOD_HEADER.encode()
            + b"DATA binary_compressed\n"
            + struct.pack("<II", 2, 24)
            + bytes([0x20, 9]),
            "back reference before the start",
        ),
        (b"\x89PNG\r\n\x1a\n\xff\xfe\n", "not ascii text"),
    ],
    ids=[
        "no-data",
        "bad-type",
        "sizes",
        "width",
        "points",
        "no-fields",
        "truncated-binary",
        "few-rows",
        "short-row",
        "not-a-number",
        "data-kind",
        "truncated-compressed",
        "compressed-size",
        "corrupt-lzf",
        "binary-junk",
    ],
)
def test_pcd_malformed_raises(tmp_path, blob, message):
    path = tmp_path / "bad.pcd"
    path.write_bytes(blob)
    with pytest.raises(ValueError, match=re.escape(message)) as e:
        F.read_pcd(path)
    assert str(path) in str(e.value)


def test_pcd_uint8_overflow_in_ascii_raises(tmp_path):
    text = (
        "FIELDS x y z i\nSIZE 4 4 4 1\nTYPE F F F U\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n"
        "DATA ascii\n1 2 3 300\n"
    )
    (tmp_path / "o.pcd").write_text(text)
    with pytest.raises(ValueError, match="field 'i' has values that are not uint8"):
        F.read_pcd(tmp_path / "o.pcd")


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"x": np.zeros(3)}, "clashes with the coordinates"),
        ({"bad name": np.zeros(3)}, "must be a non-empty word"),
        ({"i": np.zeros(4)}, "has shape (4,), expected (3,)"),
        ({"c": np.zeros(3, np.complex64)}, "unsupported dtype complex64"),
        ({"h": np.zeros(3, np.float16)}, "unsupported dtype float16"),
    ],
)
def test_write_rejects_bad_fields(tmp_path, fields, message):
    for write in (F.write_pcd, F.write_ply):
        with pytest.raises(ValueError, match=re.escape(message)):
            write(tmp_path / "x", np.zeros((3, 3), np.float32), fields)
    with pytest.raises(ValueError, match=re.escape("numeric (N, 3)")):
        F.write_pcd(tmp_path / "x", np.zeros((3, 2)))


# --- PLY ------------------------------------------------------------------------------------


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_ply_round_trip(tmp_path, binary):
    xyz, fields = cloud(seed=3)
    fields = {k: v for k, v in fields.items() if k not in ("stamp", "normal")}
    fields["scalar_intensity"] = fields["intensity"].astype(np.float32) / 3
    path = tmp_path / "c.ply"
    F.write_ply(path, xyz, fields, binary=binary)
    assert (
        f"format {'binary_little_endian' if binary else 'ascii'} 1.0"
        in path.read_bytes()[:200].decode()
    )
    assert_fields_equal(
        F.read_ply(path), {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], **fields}
    )


def test_ply_refuses_what_it_cannot_store(tmp_path):
    with pytest.raises(ValueError, match="PLY has no uint64 type"):
        F.write_ply(tmp_path / "x.ply", np.zeros((2, 3)), {"stamp_ns": np.zeros(2, np.uint64)})
    with pytest.raises(ValueError, match="PLY properties are scalars"):
        F.write_ply(tmp_path / "x.ply", np.zeros((2, 3)), {"normal": np.zeros((2, 3))})


def test_ply_big_endian_and_other_elements(tmp_path):
    head = (
        "ply\nformat binary_big_endian 1.0\nelement camera 1\nproperty uchar id\n"
        "element vertex 2\nproperty double x\nproperty double y\nproperty double z\n"
        "property ushort ring\nelement face 1\nproperty list uchar int vertex_indices\n"
        "end_header\n"
    ).encode()
    body = (
        b"\x07"
        + struct.pack(">dddH", 1, 2, 3, 5)
        + struct.pack(">dddH", 4, 5, 6, 9)
        + b"\x03"
        + struct.pack(">iii", 0, 1, 0)
    )
    (tmp_path / "be.ply").write_bytes(head + body)
    got = F.read_ply(tmp_path / "be.ply")
    np.testing.assert_array_equal(got["z"], [3.0, 6.0])
    np.testing.assert_array_equal(got["ring"], [5, 9])
    text = (
        "ply\nformat ascii 1.0\nelement camera 2\nproperty uchar id\nelement vertex 2\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n7\n8\n1 2 3\n4 5 6\n"
        "3 0 1 0\n"
    )
    (tmp_path / "a.ply").write_text(text)
    np.testing.assert_array_equal(F.read_ply(tmp_path / "a.ply")["x"], [1.0, 4.0])


PLY_HEAD = "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"


@pytest.mark.parametrize(
    "blob, message",
    [
        (b"PCD\n", "no 'ply' magic line"),
        (PLY_HEAD.encode(), "no end_header line"),
        (
            PLY_HEAD.replace("float z", "float128 z").encode() + b"end_header\n",
            "unknown type 'float128'",
        ),
        (
            PLY_HEAD.replace("binary_little_endian", "binary_middle_endian").encode()
            + b"end_header\n",
            "format 'binary_middle_endian'",
        ),
        (
            PLY_HEAD.encode() + b"end_header\n" + bytes(20),
            "truncated: 20 bytes, 2 vertices need 24",
        ),
        (
            PLY_HEAD.replace("binary_little_endian", "ascii").encode() + b"end_header\n1 2 3\n",
            "1 vertex rows, header says 2",
        ),
        (
            PLY_HEAD.replace("element vertex 2", "element vertex two").encode() + b"end_header\n",
            "count 'two' is not an integer",
        ),
        (
            PLY_HEAD.encode() + b"property list uchar int idx\nend_header\n",
            "vertex list properties",
        ),
        (PLY_HEAD.replace("vertex", "point").encode() + b"end_header\n", "no vertex element"),
        (PLY_HEAD.encode() + b"banana\nend_header\n", "'banana' is not understood"),
    ],
    ids=[
        "magic",
        "no-end",
        "type",
        "format",
        "truncated",
        "ascii-rows",
        "count",
        "list",
        "no-vertex",
        "junk-line",
    ],
)
def test_ply_malformed_raises(tmp_path, blob, message):
    path = tmp_path / "bad.ply"
    path.write_bytes(blob)
    with pytest.raises(ValueError, match=re.escape(message)) as e:
        F.read_ply(path)
    assert str(path) in str(e.value)


# --- KITTI, numpy, dispatch -----------------------------------------------------------------


def test_kitti_bin_round_trip(tmp_path):
    xyz, fields = cloud(seed=4)
    refl = fields["intensity"] / np.float32(255)
    F.write_kitti_bin(tmp_path / "k.bin", xyz, refl)
    assert (tmp_path / "k.bin").stat().st_size == 200 * 16
    a = F.read_kitti_bin(tmp_path / "k.bin")
    assert a.dtype == np.float32 and a.shape == (200, 4)
    np.testing.assert_array_equal(a[:, :3], xyz)
    np.testing.assert_array_equal(a[:, 3], refl.astype(np.float32))
    (tmp_path / "bad.bin").write_bytes(bytes(17))
    with pytest.raises(ValueError, match="17 bytes is not a whole number of KITTI points"):
        F.read_points(tmp_path / "bad.bin")
    with pytest.raises(ValueError, match="intensity must be numeric"):
        F.write_kitti_bin(tmp_path / "k.bin", xyz, refl[:5])


def test_read_points_dispatch(tmp_path):
    xyz, fields = cloud(n=50, seed=5)
    a5 = np.column_stack([xyz, fields["t"], fields["ring"], fields["offset"]])
    np.save(tmp_path / "p.npy", a5)
    got, rest = F.read_points(tmp_path / "p.npy")
    np.testing.assert_array_equal(got, xyz)
    np.testing.assert_array_equal(rest["intensity"], fields["t"])
    assert rest["extra"].shape == (50, 2)
    np.savez(tmp_path / "p.npz", xyz=xyz, ring=fields["ring"])
    got, rest = F.read_points(tmp_path / "p.npz")
    np.testing.assert_array_equal(got, xyz)
    np.testing.assert_array_equal(rest["ring"], fields["ring"])
    F.write_ply(tmp_path / "p.PLY", xyz)  # suffix case does not matter
    np.testing.assert_array_equal(F.read_points(tmp_path / "p.PLY")[0], xyz)

    np.savez(tmp_path / "short.npz", xyz=xyz, ring=fields["ring"][:3])
    with pytest.raises(ValueError, match="'ring' has shape \\(3,\\), not one value per point"):
        F.read_points(tmp_path / "short.npz")
    np.savez(tmp_path / "noxyz.npz", pts=xyz)
    with pytest.raises(ValueError, match="neither an 'xyz' array nor a lidarnn frame"):
        F.read_points(tmp_path / "noxyz.npz")
    np.save(tmp_path / "flat.npy", xyz[:, 0])
    with pytest.raises(ValueError, match="expected a numeric \\(N, >=3\\) array"):
        F.read_points(tmp_path / "flat.npy")
    # found by fuzz_formats.py (fuzz/regressions/formats/npy-*): an empty .npy raised EOFError,
    # a cut header TokenError; a zip or pickle named .npy is refused by its magic
    for name, blob in (
        ("empty.npy", b""),
        ("short.npy", b"\x93NUMPY\x01\x00"),
        ("zip.npy", b"PK\x03\x04"),
        ("pickle.npy", b"\x80\x04K\x01."),
        # a header cut inside its dict: numpy's parser raised tokenize.TokenError
        ("cut.npy", b"\x93NUMPY\x01\x00\x76\x00{'descr': '<f4', 'shape': (48,  "),
    ):
        (tmp_path / name).write_bytes(blob)
        with pytest.raises(ValueError, match="numpy"):
            F.read_points(tmp_path / name)
    # a zip member of an unknown version: zipfile raised NotImplementedError; a member without
    # the .npy magic, which numpy returns as bytes: AttributeError
    regressions = Path(__file__).resolve().parents[2] / "fuzz/regressions/formats"
    for name in ("npz-zip-version", "npz-member-not-npy"):
        (tmp_path / f"{name}.npz").write_bytes((regressions / name).read_bytes()[1:])
        with pytest.raises(ValueError, match="npz"):
            F.read_points(tmp_path / f"{name}.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable npz file"):
        F.read_points(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match="unknown point-cloud suffix '.las'"):
        F.read_points(tmp_path / "x.las")
    F.write_pcd(tmp_path / "q.pcd", xyz, binary=False)
    (tmp_path / "q.pcd").write_text(
        (tmp_path / "q.pcd").read_text().replace("FIELDS x", "FIELDS q")
    )
    with pytest.raises(ValueError, match="no x field"):
        F.read_points(tmp_path / "q.pcd")
    with pytest.raises(FileNotFoundError):
        F.read_points(tmp_path / "missing.pcd")


# --- frames ---------------------------------------------------------------------------------


def make_frame(rings=4, columns=6, seed=6):
    rng = np.random.default_rng(seed)
    valid = rng.uniform(size=(rings, columns)) < 0.7
    xyz = rng.normal(size=(rings, columns, 3)).astype(np.float32)
    xyz[~valid] = np.nan
    stamp = np.where(valid, 1_700_000_000_000_000_000 + rng.integers(0, 10**8, (rings, columns)), 0)
    return Frame(
        xyz=xyz,
        valid=valid,
        intensity=rng.integers(0, 256, (rings, columns)).astype(np.uint8),
        stamp_ns=stamp.astype(np.int64),
        sensor="rs16",
        index=7,
        raw_distance=rng.integers(0, 60000, (rings, columns)).astype(np.uint16),
        azimuth_cdeg=rng.integers(0, 36000, (rings, columns)).astype(np.uint16),
        channel_of_ring=np.arange(rings, dtype=np.uint8)[::-1].copy(),
        vertical_deg=np.linspace(-15, 15, rings),
        stamp_source="sensor",
        split_deg=12.5,
        column_step_deg=60.0,
        calibration={
            "vertical_deg": np.linspace(-15, 15, rings),
            "rx_m": 0.038,
            "source": "default",
        },
        meta={"collisions": 2, "firings": np.int64(9)},
    )


def test_frame_to_fields():
    f = make_frame()
    xyz, fields = F.frame_to_fields(f)
    assert len(xyz) == f.num_valid
    np.testing.assert_array_equal(xyz, f.points())
    r, c = np.nonzero(f.valid)  # storage order: ring, then column
    np.testing.assert_array_equal(fields["ring"], r)
    np.testing.assert_array_equal(fields["column"], c)
    np.testing.assert_array_equal(fields["stamp_ns"], f.stamp_ns[r, c])
    assert fields["intensity"].dtype == np.uint8 and fields["ring"].dtype == np.uint16
    xyz, fields = F.frame_to_fields(f, organized=True)
    assert xyz.shape == (24, 3) and np.isnan(xyz[~f.valid.reshape(-1)]).all()
    np.testing.assert_array_equal(fields["column"], np.tile(np.arange(6), 4))


@pytest.mark.parametrize("fmt", ["pcd", "ply", "bin"])
def test_write_frame_clouds(tmp_path, fmt):
    f = make_frame()
    path = tmp_path / f"f.{fmt}"
    F.write_frame(path, f)  # format from the suffix
    xyz, fields = F.read_points(path)
    np.testing.assert_array_equal(xyz, f.points())
    if fmt in ("pcd", "ply"):  # the same fields and types in both
        assert {k: v.dtype for k, v in fields.items()} == {
            "intensity": np.float32,
            "ring": np.uint16,
            "column": np.uint16,
            "time": np.float32,
        }
        np.testing.assert_array_equal(fields["ring"], np.nonzero(f.valid)[0])
        np.testing.assert_array_equal(fields["intensity"], f.intensity[f.valid])
        t = (f.stamp_ns[f.valid] - f.start_ns) * 1e-9
        np.testing.assert_allclose(fields["time"], t, rtol=1e-6, atol=1e-9)
        assert F.read_grid_comment(path)["start_ns"] == f.start_ns
    else:
        np.testing.assert_array_equal(np.rint(fields["intensity"] * 255), f.intensity[f.valid])
    with pytest.raises(ValueError, match="unknown frame format 'las'"):
        F.write_frame(path, f, "las")


def test_organized_pcd_has_a_row_a_ring(tmp_path):
    f = make_frame()
    F.write_frame(tmp_path / "o.pcd", f, organized=True)
    head = (tmp_path / "o.pcd").read_bytes()[:600].decode("ascii", "replace")
    assert f"WIDTH {f.columns}\nHEIGHT {f.rings}\n" in head and f"POINTS {f.valid.size}" in head
    xyz, fields = F.read_points(tmp_path / "o.pcd")
    assert len(xyz) == f.valid.size and np.isnan(xyz[~f.valid.reshape(-1)]).all()
    np.testing.assert_array_equal(xyz[f.valid.reshape(-1)], f.points())
    with pytest.raises(ValueError, match="organized"):
        F.write_frame(tmp_path / "o.ply", f, organized=True)


def test_frame_npz_round_trip(tmp_path):
    f = make_frame()
    f.second = make_frame(seed=8)
    F.write_frame(tmp_path / "f.npz", f)
    g = F.read_frame_npz(tmp_path / "f.npz")
    for a, b in ((f, g), (f.second, g.second)):
        for name in (
            "xyz",
            "valid",
            "intensity",
            "stamp_ns",
            "raw_distance",
            "azimuth_cdeg",
            "channel_of_ring",
            "vertical_deg",
        ):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
            assert getattr(b, name).dtype == getattr(a, name).dtype, name
        assert (b.sensor, b.index, b.stamp_source, b.split_deg, b.column_step_deg) == (
            "rs16",
            7,
            "sensor",
            12.5,
            60.0,
        )
        assert b.meta == {"collisions": 2, "firings": 9}
        assert b.calibration["rx_m"] == 0.038 and b.calibration["source"] == "default"
        np.testing.assert_array_equal(b.calibration["vertical_deg"], a.calibration["vertical_deg"])
    assert g.horizontal_deg is None and g.second.second is None
    xyz, fields = F.read_points(tmp_path / "f.npz")  # a frame npz reads as its valid points
    np.testing.assert_array_equal(xyz, f.points())

    plain = Frame(
        xyz=np.zeros((0, 0, 3), np.float32),
        valid=np.zeros((0, 0), bool),
        intensity=np.zeros((0, 0), np.uint8),
        stamp_ns=np.zeros((0, 0), np.int64),
    )
    F.write_frame(tmp_path / "e.npz", plain, "npz")
    e = F.read_frame_npz(tmp_path / "e.npz")
    assert e.shape == (0, 0) and e.raw_distance is None and e.calibration is None


def test_frame_npz_malformed(tmp_path):
    np.savez(tmp_path / "plain.npz", xyz=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="not a lidarnn frame npz"):
        F.read_frame_npz(tmp_path / "plain.npz")
    arrays = F._frame_arrays(make_frame())
    np.savez(tmp_path / "nointensity.npz", **{k: v for k, v in arrays.items() if k != "intensity"})
    with pytest.raises(ValueError, match="frame npz lacks intensity"):
        F.read_frame_npz(tmp_path / "nointensity.npz")
    np.savez(tmp_path / "shape.npz", **{**arrays, "intensity": np.zeros((2, 2), np.uint8)})
    with pytest.raises(ValueError, match="inconsistent .*intensity has shape \\(2, 2\\)"):
        F.read_frame_npz(tmp_path / "shape.npz")
    np.save(tmp_path / "one.npy", np.zeros(3))
    os.replace(tmp_path / "one.npy", tmp_path / "one.npz")
    with pytest.raises(ValueError, match="holds a single array"):
        F.read_frame_npz(tmp_path / "one.npz")


# --- real files -----------------------------------------------------------------------------


def header_count(path: Path, key: bytes) -> int:
    """The point count a file's own header declares (POINTS / element vertex)."""
    head = path.read_bytes()[:2000]
    return int(re.search(key + rb" (\d+)", head).group(1))


REAL_PCDS = [  # (file, DATA kind, points)
    ("robosense-helios16p/1691031766781547066.pcd", "ascii", 15258),
    ("robosense-helios16p/1691031766880833506.pcd", "ascii", 15795),
    ("robosense-helios16p/1691031766980937333.pcd", "ascii", 15786),
    ("robosense-helios16p/1691031767081713313.pcd", "ascii", 15708),
    ("scan-pair-hdl32/fast_gicp/251370668.pcd", "binary", 69088),
    ("scan-pair-hdl32/fast_gicp/251371071.pcd", "binary", 69792),
]


@pytest.mark.parametrize(
    "rel, kind, points", REAL_PCDS, ids=[r[0].split("/")[-1] for r in REAL_PCDS]
)
def test_real_pcd_reads_every_point(rel, kind, points):
    path = data_file(rel)
    assert f"DATA {kind}".encode() in path.read_bytes()[:1000]
    assert header_count(path, b"POINTS") == points
    data = F.read_pcd(path)
    assert all(len(v) == points for v in data.values())
    xyz, fields = F.read_points(path)
    assert xyz.shape == (points, 3) and np.isfinite(xyz).all()
    assert "intensity" in fields
    if kind == "ascii":  # the RoboSense driver's fields, with their PCD types
        assert list(fields) == [
            "intensity",
            "return_type",
            "channel",
            "azimuth",
            "elevation",
            "distance",
            "time_stamp",
        ]
        assert fields["channel"].dtype == np.uint16 and fields["channel"].max() == 15


@pytest.mark.parametrize("name, points", [("source.ply", 69792), ("target.ply", 69088)])
def test_real_ply_reads_every_vertex(name, points):
    path = data_file(f"scan-pair-hdl32/small_gicp/{name}")
    assert header_count(path, b"element vertex") == points
    xyz, fields = F.read_points(path)
    assert xyz.shape == (points, 3) and list(fields) == ["scalar_intensity"]
    # The PLY pair is the fast_gicp PCD pair re-saved by CloudCompare: the same points.
    pcd = {"source.ply": "251371071.pcd", "target.ply": "251370668.pcd"}[name]
    xyz_pcd, fields_pcd = F.read_points(data_file(f"scan-pair-hdl32/fast_gicp/{pcd}"))
    np.testing.assert_array_equal(xyz, xyz_pcd)
    np.testing.assert_array_equal(fields["scalar_intensity"], fields_pcd["intensity"])


def test_real_pcd_survives_rewrite(tmp_path):
    path = data_file(REAL_PCDS[0][0])
    xyz, fields = F.read_points(path)
    for binary in (True, False):
        F.write_pcd(tmp_path / "w.pcd", xyz, fields, binary=binary)
        got_xyz, got = F.read_points(tmp_path / "w.pcd")
        np.testing.assert_array_equal(got_xyz, xyz)
        assert_fields_equal(got, fields)
