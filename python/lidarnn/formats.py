"""Point-cloud files people use with LiDAR: PCD v0.7, PLY, KITTI .bin and numpy .npy/.npz.

numpy only. Readers return plain arrays, one per field, in file order; malformed input raises
``ValueError`` naming the file and what is wrong (a missing file raises the usual ``OSError``).

* PCD: ``ascii``, ``binary`` and ``binary_compressed`` (LZF, column-major) are read; ascii and
  binary are written. Types F4 F8 U1 U2 U4 U8 I1 I2 I4 I8, COUNT > 1 gives (N, COUNT) arrays;
  PCL's ``_`` padding fields are skipped. Organized PCDs (HEIGHT > 1) are read flat.
* PLY: ``ascii``, ``binary_little_endian`` and ``binary_big_endian`` vertex elements are read;
  ascii and binary_little_endian are written. PLY has no 64-bit integers, so those are refused.
* KITTI .bin: float32 x y z reflectance per point.
* Frames: ``write_frame`` writes a :class:`~lidarnn.frame.Frame` as a cloud (pcd, ply, bin) or,
  as npz, its whole grids; ``read_frame_npz`` reads the npz back.

Sizes a file declares are checked before anything is allocated for them: compressed data (npz
members, PCD ``binary_compressed``) may expand to at most :data:`MAX_ARRAY_BYTES` per file, and
only the npz members a reader uses are decompressed.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Optional, Union

import numpy as np

from .frame import Frame

PathLike = Union[str, os.PathLike]

#: Most bytes of array data one file may expand to (npz members read, PCD binary_compressed),
#: checked against the sizes the file declares before decompressing: a 1 MB npz can declare a
#: gigabyte of zeros. 512 MiB hold an archive of 340 RS-Helios frames (1.5 MB each) or a cloud
#: of 40 M points; past it a file is refused with this name in the message.
MAX_ARRAY_BYTES = 512 << 20

# Longest value an ascii PCD/PLY row may hold: float64 needs 24 characters to round-trip. numpy
# sizes its string table by the longest value, so one long word would cost that much per value.
_MAX_VALUE_CHARS = 64

# ---------------------------------------------------------------------------------------------
# shared helpers


def _header_lines(path: PathLike, blob: bytes, last_key: str, kind: str):
    """Yields (stripped line, offset after it) of an ascii header up to the line opening with
    ``last_key``; raises if the header never ends or is not text."""
    pos = 0
    while True:
        end = blob.find(b"\n", pos)
        if end < 0:
            raise ValueError(f"{path}: {kind} header has no {last_key} line")
        try:
            line = blob[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise ValueError(f"{path}: {kind} header is not ascii text before {last_key}") from None
        pos = end + 1
        yield line, pos
        if line.split(maxsplit=1)[:1] == [last_key]:
            return


def _parse_ascii_rows(
    path: PathLike, text_rows: list[str], columns: list[tuple[str, np.dtype, int]], kind: str
) -> list[np.ndarray]:
    """Rows of whitespace-separated values -> one array per (name, dtype, count) column."""
    width = sum(c for _, _, c in columns)
    for i, row in enumerate(text_rows):
        got = len(row.split())
        if got != width:
            raise ValueError(f"{path}: {kind} data row {i} has {got} values, expected {width}")
    words = " ".join(text_rows).split()
    longest = max(map(len, words), default=0)
    if longest > _MAX_VALUE_CHARS:
        raise ValueError(
            f"{path}: {kind} data holds a value of {longest} characters; a number "
            f"has at most {_MAX_VALUE_CHARS}"
        )
    table = np.array(words, dtype=str).reshape(len(text_rows), width)
    out, col = [], 0
    for name, dtype, count in columns:
        cells = table[:, col : col + count]
        col += count
        try:
            values = cells.astype(dtype)
        except (ValueError, OverflowError):
            raise ValueError(
                f"{path}: {kind} field {name!r} has values that are not {np.dtype(dtype).name}"
            ) from None
        out.append(values[:, 0] if count == 1 else values)
    return out


def _check_xyz(xyz) -> np.ndarray:
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or xyz.dtype.kind not in "fiu":
        raise ValueError(f"xyz must be a numeric (N, 3) array, got {xyz.dtype} {xyz.shape}")
    # float64 stays float64 (PCD F8 / PLY double); everything else is stored as float32.
    return xyz.astype(np.float64 if xyz.dtype == np.float64 else np.float32, copy=False)


def _check_fields(fields: Optional[Mapping], n: int, fmt: str) -> dict[str, np.ndarray]:
    out = {}
    for name, values in (fields or {}).items():
        if not isinstance(name, str) or not name or any(ch.isspace() for ch in name):
            raise ValueError(f"{fmt} field name {name!r} must be a non-empty word")
        if name in ("x", "y", "z"):
            raise ValueError(f"{fmt} field {name!r} clashes with the coordinates; pass it in xyz")
        values = np.asarray(values)
        if values.dtype == bool:
            values = values.astype(np.uint8)
        if values.dtype.newbyteorder("=") not in _PCD_CODE:  # the numpy ints, float32/64
            raise ValueError(f"{fmt} field {name!r} has unsupported dtype {values.dtype}")
        if values.ndim not in (1, 2) or values.shape[0] != n:
            raise ValueError(
                f"{fmt} field {name!r} has shape {values.shape}, expected ({n},) or ({n}, k)"
            )
        out[name] = values
    return out


def _xyz_from(path: PathLike, data: dict[str, np.ndarray]) -> tuple[np.ndarray, dict]:
    missing = [c for c in ("x", "y", "z") if c not in data]
    if missing:
        raise ValueError(f"{path}: no {' '.join(missing)} field(s) in {sorted(data)}")
    xyz = np.stack([np.asarray(data[c], dtype=np.float32).reshape(-1) for c in "xyz"], axis=1)
    return xyz, {k: v for k, v in data.items() if k not in ("x", "y", "z")}


# ---------------------------------------------------------------------------------------------
# PCD

_PCD_TYPES = {
    ("F", 4): np.float32,
    ("F", 8): np.float64,
    ("U", 1): np.uint8,
    ("U", 2): np.uint16,
    ("U", 4): np.uint32,
    ("U", 8): np.uint64,
    ("I", 1): np.int8,
    ("I", 2): np.int16,
    ("I", 4): np.int32,
    ("I", 8): np.int64,
}
_PCD_CODE = {np.dtype(t): code for code, t in _PCD_TYPES.items()}


def _lzf_decompress(path: PathLike, src: bytes, out_len: int) -> bytes:
    """LZF (liblzf, as PCL writes it): a control byte < 32 starts a literal run of ctrl + 1
    bytes; otherwise it is a back reference of length (ctrl >> 5) + 2 (7 = extended by the next
    byte) to offset ((ctrl & 31) << 8 | next byte) + 1 behind the output end."""
    out = bytearray()
    i, n = 0, len(src)
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < 32:
            length = ctrl + 1
            if i + length > n:
                raise ValueError(f"{path}: binary_compressed data: literal run past the end")
            out += src[i : i + length]
            i += length
        else:
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    raise ValueError(f"{path}: binary_compressed data: truncated back reference")
                length += src[i]
                i += 1
            if i >= n:
                raise ValueError(f"{path}: binary_compressed data: truncated back reference")
            ref = len(out) - (((ctrl & 0x1F) << 8) | src[i]) - 1
            i += 1
            length += 2
            if ref < 0:
                raise ValueError(f"{path}: binary_compressed data: back reference before the start")
            if ref + length <= len(out):
                out += out[ref : ref + length]
            else:  # an overlapping copy repeats the period out[ref:] (byte by byte in liblzf)
                period = out[ref:]
                out += (period * (length // len(period) + 1))[:length]
        if len(out) > out_len:
            raise ValueError(
                f"{path}: binary_compressed data inflates past the declared {out_len} bytes"
            )
    if len(out) != out_len:
        raise ValueError(
            f"{path}: binary_compressed data inflates to {len(out)} bytes, header says {out_len}"
        )
    return bytes(out)


def read_pcd(path: PathLike) -> dict[str, np.ndarray]:
    """Reads a PCD (v0.7; ascii, binary or binary_compressed) into {field name: array}."""
    blob = Path(path).read_bytes()
    header: dict[str, list[str]] = {}
    data_pos = 0
    for line, data_pos in _header_lines(path, blob, "DATA", "PCD"):
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        if key in header:
            raise ValueError(f"{path}: PCD header has {key} twice")
        header[key] = values
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT"):
        if key not in header:
            raise ValueError(f"{path}: PCD header has no {key} line")
    names = header["FIELDS"]
    counts = header.get("COUNT", ["1"] * len(names))
    if not (len(names) == len(header["SIZE"]) == len(header["TYPE"]) == len(counts)):
        raise ValueError(f"{path}: PCD header FIELDS/SIZE/TYPE/COUNT lengths differ")
    try:
        sizes = [int(s) for s in header["SIZE"]]
        counts = [int(c) for c in counts]
        width, height = int(header["WIDTH"][0]), int(header["HEIGHT"][0])
        points = int(header["POINTS"][0]) if "POINTS" in header else width * height
    except (ValueError, IndexError):
        raise ValueError(
            f"{path}: PCD header SIZE/COUNT/WIDTH/HEIGHT/POINTS must be integers"
        ) from None
    if width < 0 or height < 0 or points != width * height:
        raise ValueError(f"{path}: PCD header POINTS {points} != WIDTH {width} x HEIGHT {height}")
    dtypes = []
    for name, type_code, size, count in zip(names, header["TYPE"], sizes, counts):
        if (type_code, size) not in _PCD_TYPES:
            raise ValueError(f"{path}: PCD field {name!r} has unknown TYPE {type_code} SIZE {size}")
        if count < 1:
            raise ValueError(f"{path}: PCD field {name!r} has COUNT {count}")
        dtypes.append(np.dtype(_PCD_TYPES[(type_code, size)]).newbyteorder("<"))
    data_kind = header["DATA"][0] if header["DATA"] else ""
    keep = [i for i, name in enumerate(names) if name != "_"]  # PCL pads with "_" fields
    body = blob[data_pos:]

    if data_kind == "ascii":
        try:
            rows = [r for r in body.decode("ascii").splitlines() if r.strip()]
        except UnicodeDecodeError:
            raise ValueError(f"{path}: PCD ascii data is not ascii text") from None
        if len(rows) != points:
            raise ValueError(f"{path}: PCD ascii data has {len(rows)} rows, POINTS says {points}")
        parsed = _parse_ascii_rows(path, rows, list(zip(names, dtypes, counts)), "PCD")
        return {names[i]: _native(parsed[i], counts[i]) for i in keep}

    record = np.dtype([(f"f{i}", dt, (c,)) for i, (dt, c) in enumerate(zip(dtypes, counts))])
    if data_kind == "binary":
        need = points * record.itemsize
        if len(body) < need:
            raise ValueError(
                f"{path}: PCD binary data truncated: {len(body)} bytes, {points} points need {need}"
            )
        rec = np.frombuffer(body, dtype=record, count=points)
        return {names[i]: _native(rec[f"f{i}"], counts[i]) for i in keep}
    if data_kind == "binary_compressed":
        if len(body) < 8:
            raise ValueError(f"{path}: PCD binary_compressed data has no size header")
        packed, unpacked = np.frombuffer(body[:8], dtype="<u4").tolist()
        if unpacked > MAX_ARRAY_BYTES:
            raise ValueError(
                f"{path}: PCD binary_compressed declares {unpacked} bytes, over the "
                f"limit of {MAX_ARRAY_BYTES} bytes (lidarnn.formats.MAX_ARRAY_BYTES)"
            )
        if unpacked != points * record.itemsize:
            raise ValueError(
                f"{path}: PCD binary_compressed declares {unpacked} bytes, {points} "
                f"points need {points * record.itemsize}"
            )
        if len(body) - 8 < packed:
            raise ValueError(
                f"{path}: PCD binary_compressed data truncated: {len(body) - 8} "
                f"bytes, header says {packed}"
            )
        raw = _lzf_decompress(path, body[8 : 8 + packed], unpacked) if unpacked else b""
        out, offset = {}, 0
        for i, (dt, c) in enumerate(zip(dtypes, counts)):  # column-major: field after field
            column = np.frombuffer(raw, dtype=dt, count=points * c, offset=offset)
            offset += points * c * dt.itemsize
            if i in keep:
                out[names[i]] = _native(column, c)
        return out
    raise ValueError(f"{path}: PCD DATA {data_kind!r} is not ascii, binary or binary_compressed")


def _native(values: np.ndarray, count: int) -> np.ndarray:
    """(N, count) file-order values -> native byte order, (N,) when count is 1."""
    values = values.reshape(len(values), count).astype(values.dtype.newbyteorder("="))
    return values[:, 0].copy() if count == 1 else values


def write_pcd(
    path: PathLike, xyz, fields: Optional[Mapping] = None, binary: bool = True, comment: str = ""
) -> None:
    """Writes a PCD v0.7 cloud: x y z (F4, or F8 for float64 xyz) then ``fields`` in order, each
    (N,) or (N, k) (COUNT k) of a numpy integer or float dtype (bool as U1); e.g. intensity
    uint8 -> U 1, ring uint16 -> U 2, stamp uint64 -> U 8, t float64 -> F 8. ``comment``: one
    more ``#`` header line."""
    xyz = _check_xyz(xyz)
    n = len(xyz)
    columns = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], **_check_fields(fields, n, "PCD")}
    names, types, sizes, counts = [], [], [], []
    for name, values in columns.items():
        code, size = _PCD_CODE[values.dtype.newbyteorder("=")]
        names.append(name)
        types.append(code)
        sizes.append(str(size))
        counts.append(str(1 if values.ndim == 1 else values.shape[1]))
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        + (f"# {comment}\n" if comment else "")
        + "VERSION 0.7\n"
        f"FIELDS {' '.join(names)}\nSIZE {' '.join(sizes)}\nTYPE {' '.join(types)}\n"
        f"COUNT {' '.join(counts)}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\nDATA {'binary' if binary else 'ascii'}\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            f.write(_records(columns).tobytes())
        elif n:
            f.write(_ascii_rows(columns).encode("ascii"))


def _records(columns: Mapping[str, np.ndarray], byteorder: str = "<") -> np.ndarray:
    """Row-major records of the columns (each (N,) or (N, k))."""
    n = len(next(iter(columns.values())))
    layout = [(name, v.dtype.newbyteorder(byteorder), v.shape[1:]) for name, v in columns.items()]
    rec = np.empty(n, dtype=layout)
    for name, values in columns.items():
        rec[name] = values
    return rec


def _ascii_rows(columns: Mapping[str, np.ndarray]) -> str:
    """One line per point; floats with enough digits to round-trip (9 for float32, 17 for
    float64)."""
    parts = []
    for values in columns.values():
        fmt = {"f": "%.9g" if values.dtype.itemsize <= 4 else "%.17g"}.get(values.dtype.kind, "%d")
        values = values.reshape(len(values), -1)
        parts.extend(np.char.mod(fmt, values[:, j]) for j in range(values.shape[1]))
    return "\n".join(" ".join(row) for row in zip(*parts)) + "\n"


# ---------------------------------------------------------------------------------------------
# PLY

_PLY_TYPES = {
    "char": np.int8,
    "int8": np.int8,
    "uchar": np.uint8,
    "uint8": np.uint8,
    "short": np.int16,
    "int16": np.int16,
    "ushort": np.uint16,
    "uint16": np.uint16,
    "int": np.int32,
    "int32": np.int32,
    "uint": np.uint32,
    "uint32": np.uint32,
    "float": np.float32,
    "float32": np.float32,
    "double": np.float64,
    "float64": np.float64,
}
_PLY_NAME = {
    np.dtype(np.int8): "char",
    np.dtype(np.uint8): "uchar",
    np.dtype(np.int16): "short",
    np.dtype(np.uint16): "ushort",
    np.dtype(np.int32): "int",
    np.dtype(np.uint32): "uint",
    np.dtype(np.float32): "float",
    np.dtype(np.float64): "double",
}


def read_ply(path: PathLike) -> dict[str, np.ndarray]:
    """Reads the vertex element of a PLY (ascii or binary, either endianness) into {property:
    array}. Elements after the vertices (faces, ...) are ignored."""
    blob = Path(path).read_bytes()
    if not blob.startswith(b"ply\n") and not blob.startswith(b"ply\r\n"):
        raise ValueError(f"{path}: not a PLY file (no 'ply' magic line)")
    fmt = None
    elements: list[list] = []  # [name, count, [(property, dtype) or (property, None) for lists]]
    data_pos = 0
    for line, data_pos in _header_lines(path, blob, "end_header", "PLY"):
        words = line.split()
        if not words or words[0] in ("ply", "comment", "obj_info", "end_header"):
            continue
        if words[0] == "format" and len(words) == 3:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                elements.append([words[1], int(words[2]), []])
            except ValueError:
                raise ValueError(
                    f"{path}: PLY element {words[1]!r} count {words[2]!r} is not an integer"
                ) from None
        elif words[0] == "property" and elements:
            if len(words) == 5 and words[1] == "list":
                elements[-1][2].append((words[4], None))
            elif len(words) == 3:
                if words[1] not in _PLY_TYPES:
                    raise ValueError(
                        f"{path}: PLY property {words[2]!r} has unknown type {words[1]!r}"
                    )
                elements[-1][2].append((words[2], np.dtype(_PLY_TYPES[words[1]])))
            else:
                raise ValueError(f"{path}: PLY header line {line!r} is malformed")
        else:
            raise ValueError(f"{path}: PLY header line {line!r} is not understood")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"{path}: PLY format {fmt!r} is not ascii or binary_*_endian")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise ValueError(f"{path}: PLY has no vertex element")
    at = names.index("vertex")
    _, count, props = elements[at]
    if any(dt is None for _, dt in props):
        raise ValueError(f"{path}: PLY vertex list properties are not supported")
    if count < 0:
        raise ValueError(f"{path}: PLY vertex count {count} is negative")
    body = blob[data_pos:]

    if fmt == "ascii":
        try:
            rows = [r for r in body.decode("ascii").splitlines() if r.strip()]
        except UnicodeDecodeError:
            raise ValueError(f"{path}: PLY ascii data is not ascii text") from None
        first = sum(e[1] for e in elements[:at])  # one row per element instance
        rows = rows[first : first + count]
        if len(rows) != count:
            raise ValueError(
                f"{path}: PLY ascii data truncated: {len(rows)} vertex rows, header says {count}"
            )
        parsed = _parse_ascii_rows(path, rows, [(p, dt, 1) for p, dt in props], "PLY")
        return {p: values for (p, _), values in zip(props, parsed)}

    order = "<" if fmt == "binary_little_endian" else ">"
    offset = 0
    for name, n_items, element_props in elements[:at]:
        if any(dt is None for _, dt in element_props):
            raise ValueError(
                f"{path}: PLY element {name!r} with list properties before the "
                f"vertices is not supported"
            )
        offset += n_items * sum(dt.itemsize for _, dt in element_props)
    record = np.dtype([(p, dt.newbyteorder(order)) for p, dt in props])
    need = offset + count * record.itemsize
    if len(body) < need:
        raise ValueError(
            f"{path}: PLY binary data truncated: {len(body)} bytes, {count} vertices need {need}"
        )
    rec = np.frombuffer(body, dtype=record, count=count, offset=offset)
    return {p: rec[p].astype(dt.newbyteorder("="), copy=True) for p, dt in props}


def write_ply(
    path: PathLike, xyz, fields: Optional[Mapping] = None, binary: bool = True, comment: str = ""
) -> None:
    """Writes a PLY vertex cloud (binary_little_endian or ascii): x y z (float, or double for
    float64 xyz) then one scalar property per ``fields`` entry (N,); ``comment``: one more
    comment line."""
    xyz = _check_xyz(xyz)
    n = len(xyz)
    columns = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], **_check_fields(fields, n, "PLY")}
    lines = (
        [
            "ply",
            f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
            "comment written by lidarnn",
        ]
        + ([f"comment {comment}"] if comment else [])
        + [f"element vertex {n}"]
    )
    for name, values in columns.items():
        if values.ndim != 1:
            raise ValueError(f"PLY field {name!r} must be (N,): PLY properties are scalars")
        dtype = values.dtype.newbyteorder("=")
        if dtype not in _PLY_NAME:
            raise ValueError(
                f"PLY field {name!r}: PLY has no {dtype} type (no 64-bit integers); "
                f"convert it first"
            )
        lines.append(f"property {_PLY_NAME[dtype]} {name}")
    lines.append("end_header")
    with open(path, "wb") as f:
        f.write(("\n".join(lines) + "\n").encode("ascii"))
        if binary:
            f.write(_records(columns).tobytes())
        elif n:
            f.write(_ascii_rows(columns).encode("ascii"))


# ---------------------------------------------------------------------------------------------
# KITTI .bin


def write_kitti_bin(path: PathLike, xyz, intensity) -> None:
    """KITTI velodyne .bin: float32 x y z reflectance per point (KITTI's reflectance is 0..1)."""
    xyz = _check_xyz(xyz)
    intensity = np.asarray(intensity)
    if intensity.shape != (len(xyz),) or intensity.dtype.kind not in "fiub":
        raise ValueError(
            f"intensity must be numeric ({len(xyz)},), got {intensity.dtype} {intensity.shape}"
        )
    np.column_stack([xyz, intensity]).astype("<f4").tofile(path)


def read_kitti_bin(path: PathLike) -> np.ndarray:
    """(N, 4) float32 x y z reflectance."""
    with open(path, "rb") as fh:  # read straight into the array: no bytes copy (a 2 MB scan)
        size = os.fstat(fh.fileno()).st_size
        if size % 16:
            raise ValueError(
                f"{path}: {size} bytes is not a whole number of KITTI points "
                f"(4 float32 = 16 bytes each)"
            )
        a = np.fromfile(fh, dtype="<f4", count=size // 4)
    if a.size * 4 != size:
        raise ValueError(f"{path}: read {a.size * 4} of its {size} bytes")
    return a.reshape(-1, 4).astype(np.float32, copy=False)


# ---------------------------------------------------------------------------------------------
# any file


def read_points(path: PathLike) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """xyz float32 (N, 3) and the other per-point fields, by suffix:
    .pcd/.ply (every field), .bin (KITTI: intensity), .npy ((N, >=3): column 3 is intensity,
    columns 4.. are returned as ``extra`` (N, k)), .npz (a ``write_frame`` grid file: its valid
    points as ``frame_to_fields``; else an ``xyz`` (N, 3) array plus per-point arrays).
    A file over MAX_ARRAY_BYTES is refused before it is read."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".pcd", ".ply", ".bin", ".npy", ".npz"):
        raise ValueError(
            f"{path}: unknown point-cloud suffix {suffix!r} (expected .pcd .ply .bin .npy .npz)"
        )
    size = os.stat(path).st_size  # a missing file: the usual OSError
    if suffix != ".npz" and size > MAX_ARRAY_BYTES:  # npz members are checked one by one
        raise ValueError(
            f"{path}: {size} bytes, over the limit of {MAX_ARRAY_BYTES} bytes a "
            f"point-cloud file may hold (lidarnn.formats.MAX_ARRAY_BYTES)"
        )
    if suffix == ".pcd":
        return _xyz_from(path, read_pcd(path))
    if suffix == ".ply":
        return _xyz_from(path, read_ply(path))
    if suffix == ".bin":
        a = read_kitti_bin(path)
        return np.ascontiguousarray(a[:, :3]), {"intensity": a[:, 3]}
    if suffix == ".npy":
        with open(path, "rb") as fh:
            if fh.read(6) != b"\x93NUMPY":  # else np.load would also try zip and pickle files
                raise ValueError(f"{path}: not a numpy .npy file (no \\x93NUMPY magic)")
        try:
            a = np.load(path, allow_pickle=False)
        except _NUMPY_ERRORS as e:
            raise ValueError(
                f"{path}: not a plain numpy array file ({type(e).__name__}: {e})"
            ) from None
        if a.ndim != 2 or a.shape[1] < 3 or a.dtype.kind not in "fiu":
            raise ValueError(f"{path}: expected a numeric (N, >=3) array, got {a.dtype} {a.shape}")
        fields = {}
        if a.shape[1] >= 4:
            fields["intensity"] = a[:, 3].copy()
        if a.shape[1] >= 5:
            fields["extra"] = a[:, 4:].copy()
        return np.ascontiguousarray(a[:, :3], dtype=np.float32), fields
    if suffix == ".npz":
        with _Npz(path) as npz:
            return _points_npz(path, npz)
    raise ValueError(
        f"{path}: unknown point-cloud suffix {suffix!r} (expected .pcd .ply .bin .npy .npz)"
    )


def _points_npz(path: PathLike, npz: "_Npz") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    if _FRAME_KEY in npz:
        return frame_to_fields(_frame_from_arrays(path, npz))
    if "xyz" not in npz:
        raise ValueError(f"{path}: npz has neither an 'xyz' array nor a lidarnn frame")
    shape, dtype = npz.shape("xyz")  # every shape checked before any member is read
    if len(shape) != 2 or shape[1] != 3 or dtype.kind not in "fiu":
        raise ValueError(f"{path}: 'xyz' must be a numeric (N, 3) array, got {dtype} {shape}")
    others = [k for k in npz.keys() if k != "xyz"]
    for key in others:
        member_shape, _ = npz.shape(key)
        if len(member_shape) == 0 or member_shape[0] != shape[0]:
            raise ValueError(
                f"{path}: array {key!r} has shape {member_shape}, not one value "
                f"per point ({shape[0]})"
            )
    return npz["xyz"].astype(np.float32), {k: npz[k] for k in others}


# ---------------------------------------------------------------------------------------------
# frames

_FRAME_KEY = "lidarnn_frame"  # npz format version
_FRAME_VERSION = 1
_GRIDS = ("xyz", "valid", "intensity", "stamp_ns")
_OPTIONAL = ("raw_distance", "azimuth_cdeg", "channel_of_ring", "vertical_deg", "horizontal_deg")


def frame_to_fields(
    frame: Frame, organized: bool = False
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """xyz float32 (N, 3) and fields intensity (uint8), ring, column (uint16), stamp_ns (int64)
    of the valid points in storage order (ring, then column); ``organized``: every cell, row-major
    (N = rings * columns), NaN xyz where invalid."""

    def pick(grid: np.ndarray) -> np.ndarray:
        cells = grid.reshape(-1, *grid.shape[2:]) if organized else grid[frame.valid]
        return np.ascontiguousarray(cells)

    fields = {
        "intensity": pick(frame.intensity).astype(np.uint8, copy=False),
        "ring": pick(frame.ring),
        "column": pick(frame.column),
        "stamp_ns": pick(frame.stamp_ns).astype(np.int64, copy=False),
    }
    return pick(frame.xyz).astype(np.float32, copy=False), fields


def write_frame(path: PathLike, frame: Frame, fmt: Optional[str] = None) -> None:
    """Writes a frame as ``fmt`` (pcd, ply, bin or npz; None: from the suffix).

    pcd: the valid points with intensity, ring, column, stamp_ns; ply: the same, with the time as
    ``t`` float64 seconds since ``frame.stamp`` (PLY has no 64-bit integers; NaN where a point has
    no stamp, no ``t`` when the frame has none); bin: KITTI, intensity / 255 as reflectance;
    npz: the whole grids and metadata (calibration arrays come back as numpy arrays), read back
    by :func:`read_frame_npz`.
    """
    fmt = (fmt or Path(path).suffix.lstrip(".")).lower()
    if fmt == "npz":
        with open(path, "wb") as f:
            np.savez_compressed(f, **_frame_arrays(frame))
        return
    xyz, fields = frame_to_fields(frame)
    grid = grid_comment_of(frame)
    if fmt == "pcd":
        write_pcd(path, xyz, fields, comment=grid)
    elif fmt == "ply":
        stamp = fields.pop("stamp_ns")
        if frame.stamp:
            fields["t"] = np.where(stamp != 0, (stamp - frame.stamp) * 1e-9, np.nan)
        write_ply(path, xyz, fields, comment=grid)
    elif fmt == "bin":
        write_kitti_bin(path, xyz, fields["intensity"] / np.float32(255))
    else:
        raise ValueError(f"{path}: unknown frame format {fmt!r} (expected pcd, ply, bin or npz)")


_GRID_COMMENT = "lidarnn grid"


def grid_comment_of(frame: Frame) -> str:
    """The header comment a frame's PCD/PLY carries: its grid, so that reading the ring and
    column fields back gives the same rings x columns (the last columns may hold no point)."""
    return (
        f"{_GRID_COMMENT} rings={frame.rings} columns={frame.columns} "
        f"split_deg={frame.split_deg:.9g}"
    )


def read_grid_comment(path: PathLike) -> Optional[dict]:
    """{"rings", "columns", "split_deg"} from a PCD/PLY header written by write_frame, else
    None (any other file, or no such comment)."""
    if Path(path).suffix.lower() not in (".pcd", ".ply"):
        return None
    with open(path, "rb") as fh:
        head = fh.read(4096)
    for raw in head.split(b"\n")[:40]:
        line = raw.decode("ascii", "replace").strip().lstrip("#").strip()
        if line.startswith("comment "):
            line = line[len("comment ") :]
        if not line.startswith(_GRID_COMMENT + " "):
            continue
        try:
            values = dict(w.split("=", 1) for w in line[len(_GRID_COMMENT) :].split())
            return {
                "rings": int(values["rings"]),
                "columns": int(values["columns"]),
                "split_deg": float(values.get("split_deg", 0.0)),
            }
        except (ValueError, KeyError):
            return None
    return None


def _frame_arrays(frame: Frame, prefix: str = "") -> dict[str, np.ndarray]:
    out = {prefix + name: np.asarray(getattr(frame, name)) for name in _GRIDS}
    out.update(
        {
            prefix + name: np.asarray(getattr(frame, name))
            for name in _OPTIONAL
            if getattr(frame, name) is not None
        }
    )

    def plain(o):
        if isinstance(o, np.generic):
            return o.item()
        raise ValueError(f"frame value {o!r} (meta or calibration) is not JSON-serializable")

    calibration_scalars = {}
    for key, value in (frame.calibration or {}).items():
        if isinstance(value, (np.ndarray, list, tuple)):
            out[f"{prefix}calibration.{key}"] = np.asarray(value)
        else:
            calibration_scalars[key] = value
    if frame.calibration is not None:
        out[prefix + "calibration"] = np.array(json.dumps(calibration_scalars, default=plain))
    out.update(
        {
            prefix + "sensor": np.array(frame.sensor),
            prefix + "index": np.array(frame.index),
            prefix + "stamp_source": np.array(frame.stamp_source),
            prefix + "split_deg": np.array(frame.split_deg),
            prefix + "column_step_deg": np.array(frame.column_step_deg),
            prefix + "meta": np.array(json.dumps(frame.meta, default=plain)),
        }
    )
    if not prefix.endswith("second_"):
        if not prefix:
            out[_FRAME_KEY] = np.array(_FRAME_VERSION)
        if frame.second is not None:
            out.update(_frame_arrays(frame.second, prefix + "second_"))
    return out


# numpy's .npy / .npz readers (and zipfile, zlib under them) raise many types on bad bytes;
# fuzz_formats.py found EOFError (a cut header), tokenize.TokenError (its header parser) and
# NotImplementedError (zipfile: an unknown version), besides ValueError and BadZipFile. These
# try blocks hold only those library calls, so every Exception there is the file's fault and
# becomes a ValueError naming the file and the original type.
_NUMPY_ERRORS = (Exception,)


class _Npz:
    """The arrays of an npz archive, each read when first asked for. Before a member is
    decompressed its .npy header is read and its size checked: within its zip entry's declared
    uncompressed size (zipfile never inflates past that) and, with the members read before it,
    within MAX_ARRAY_BYTES. Members nobody asks for are never decompressed."""

    def __init__(self, path: PathLike):
        self.path = path
        with open(path, "rb") as fh:  # a missing file: the usual OSError
            if fh.read(6) == b"\x93NUMPY":
                raise ValueError(f"{path}: holds a single array, not an npz archive")
        try:
            self._zip = zipfile.ZipFile(path)
            self._entries = {
                (i.filename[:-4] if i.filename.endswith(".npy") else i.filename): i
                for i in self._zip.infolist()
            }
        except _NUMPY_ERRORS as e:
            raise ValueError(f"{path}: not a readable npz file ({type(e).__name__}: {e})") from None
        self._headers: dict[str, tuple] = {}
        self._left = MAX_ARRAY_BYTES

    def __enter__(self) -> "_Npz":
        return self

    def __exit__(self, *exc) -> None:
        self._zip.close()

    def keys(self) -> list[str]:
        return list(self._entries)

    def __contains__(self, key: str) -> bool:
        return key in self._entries

    def _header(self, key: str) -> tuple[tuple, np.dtype, int, int]:
        """(shape, dtype, data bytes, header bytes) from the member's .npy header."""
        if key in self._headers:
            return self._headers[key]
        if key not in self._entries:
            raise ValueError(f"{self.path}: npz has no member {key!r}")
        magic, header = b"", None
        try:
            with self._zip.open(self._entries[key]) as fp:
                magic = fp.read(8)
                read = {
                    b"\x93NUMPY\x01\x00": np.lib.format.read_array_header_1_0,
                    b"\x93NUMPY\x02\x00": np.lib.format.read_array_header_2_0,
                }.get(magic)
                if read is not None:
                    shape, _, dtype = read(fp)
                    header = (tuple(shape), dtype, fp.tell())
        except _NUMPY_ERRORS as e:  # a cut or corrupt member, an unknown zip version
            raise ValueError(
                f"{self.path}: npz member {key!r} unreadable ({type(e).__name__}: {e})"
            ) from None
        if not magic.startswith(b"\x93NUMPY"):
            raise ValueError(f"{self.path}: npz member {key!r} is not a numpy array")
        if header is None:
            raise ValueError(
                f"{self.path}: npz member {key!r}: .npy version {tuple(magic[6:])} "
                f"is not read (1.0 and 2.0 are)"
            )
        shape, dtype, offset = header
        nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
        self._headers[key] = (shape, dtype, nbytes, offset)
        return self._headers[key]

    def shape(self, key: str) -> tuple[tuple, np.dtype]:
        """The member's shape and dtype, from its header alone."""
        shape, dtype, _, _ = self._header(key)
        return shape, dtype

    def __getitem__(self, key: str) -> np.ndarray:
        shape, dtype, nbytes, offset = self._header(key)
        entry = self._entries[key]
        if nbytes > entry.file_size - offset:
            raise ValueError(
                f"{self.path}: npz member {key!r} declares {nbytes} bytes of "
                f"{dtype} {shape}, its zip entry holds {entry.file_size - offset}"
            )
        if nbytes > self._left:
            raise ValueError(
                f"{self.path}: npz member {key!r} declares {nbytes} bytes; with the "
                f"members read before it that exceeds the limit of "
                f"{MAX_ARRAY_BYTES} bytes (lidarnn.formats.MAX_ARRAY_BYTES)"
            )
        try:
            with self._zip.open(entry) as fp:
                array = np.lib.format.read_array(fp, allow_pickle=False)
        except _NUMPY_ERRORS as e:  # a truncated member, or object arrays (pickles are refused)
            raise ValueError(
                f"{self.path}: npz member unreadable ({type(e).__name__}: {e})"
            ) from None
        self._left -= nbytes
        return array

    def get(self, key: str, default=None):
        return self[key] if key in self else default


def _frame_from_arrays(path: PathLike, a: _Npz, prefix: str = "") -> Frame:
    if prefix == "" and int(a[_FRAME_KEY]) != _FRAME_VERSION:
        raise ValueError(
            f"{path}: lidarnn frame npz version {int(a[_FRAME_KEY])}, this reader "
            f"knows {_FRAME_VERSION}"
        )
    missing = [k for k in _GRIDS + ("sensor", "index", "meta") if prefix + k not in a]
    if missing:
        raise ValueError(f"{path}: frame npz lacks {', '.join(prefix + k for k in missing)}")
    try:
        calibration = None
        if prefix + "calibration" in a:
            calibration = json.loads(str(a[prefix + "calibration"]))
            tag = prefix + "calibration."
            calibration.update({k[len(tag) :]: a[k] for k in a.keys() if k.startswith(tag)})
        frame = Frame(
            xyz=a[prefix + "xyz"].astype(np.float32, copy=False),
            valid=a[prefix + "valid"].astype(bool, copy=False),
            intensity=a[prefix + "intensity"].astype(np.uint8, copy=False),
            stamp_ns=a[prefix + "stamp_ns"].astype(np.int64, copy=False),
            sensor=str(a[prefix + "sensor"]),
            index=int(a[prefix + "index"]),
            stamp_source=str(a.get(prefix + "stamp_source", "none")),
            split_deg=float(a.get(prefix + "split_deg", 0.0)),
            column_step_deg=float(a.get(prefix + "column_step_deg", 0.0)),
            meta=json.loads(str(a[prefix + "meta"])),
            calibration=calibration,
            **{k: a[prefix + k] for k in _OPTIONAL if prefix + k in a},
        )
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: frame npz is inconsistent ({e})") from None
    if not prefix.endswith("second_") and prefix + "second_xyz" in a:
        frame.second = _frame_from_arrays(path, a, prefix + "second_")
    return frame


def read_frame_npz(path: PathLike) -> Frame:
    """The frame written by ``write_frame(path, frame, "npz")``."""
    with _Npz(path) as arrays:
        if _FRAME_KEY not in arrays:
            raise ValueError(f"{path}: not a lidarnn frame npz (no {_FRAME_KEY!r} entry)")
        return _frame_from_arrays(path, arrays)


_ARCHIVE_KEY = "lidarnn_archive_frames"


def write_archive(path: PathLike, frames) -> None:
    """All frames (organized grids and metadata) in one compressed npz: ``frame000000/xyz``, ..."""
    frames = list(frames)
    out = {_FRAME_KEY: np.array(_FRAME_VERSION), _ARCHIVE_KEY: np.array(len(frames))}
    for i, f in enumerate(frames):
        out.update(_frame_arrays(f, f"frame{i:06d}/"))
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **out)


def read_archive(path: PathLike) -> list[Frame]:
    """The frames written by :func:`write_archive`, in order (together within
    MAX_ARRAY_BYTES)."""
    with _Npz(path) as arrays:
        if _ARCHIVE_KEY not in arrays:
            raise ValueError(f"{path}: not a lidarnn frame archive (no {_ARCHIVE_KEY!r} entry)")
        if int(arrays[_FRAME_KEY]) != _FRAME_VERSION:
            raise ValueError(
                f"{path}: archive version {int(arrays[_FRAME_KEY])}, this reader "
                f"knows {_FRAME_VERSION}"
            )
        return [
            _frame_from_arrays(path, arrays, f"frame{i:06d}/")
            for i in range(int(arrays[_ARCHIVE_KEY]))
        ]
