"""PCD v0.7: ascii, binary and binary_compressed (LZF, column-major) read; ascii and binary
written."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ._common import (
    _PCD_CODE,
    _PCD_TYPES,
    MAX_ARRAY_BYTES,
    PathLike,
    _ascii_rows,
    _check_fields,
    _check_xyz,
    _header_lines,
    _parse_ascii_rows,
    _records,
)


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
    header, data_pos = _pcd_header(path, blob)
    layout = _pcd_layout(path, header)
    decode = _PCD_DECODERS.get(layout.data_kind)
    if decode is None:
        raise ValueError(
            f"{path}: PCD DATA {layout.data_kind!r} is not ascii, binary or binary_compressed"
        )
    return decode(path, blob[data_pos:], layout)


@dataclass
class _PcdLayout:
    """The fields a PCD header declares: names, little-endian dtypes and counts, in file order."""

    names: list[str]
    dtypes: list[np.dtype]
    counts: list[int]
    points: int
    data_kind: str

    @property
    def keep(self) -> list[int]:
        """The fields returned: PCL pads with "_" fields."""
        return [i for i, name in enumerate(self.names) if name != "_"]

    def record(self) -> np.dtype:
        """One point's row-major record."""
        return np.dtype(
            [(f"f{i}", dt, (c,)) for i, (dt, c) in enumerate(zip(self.dtypes, self.counts))]
        )


def _pcd_header(path: PathLike, blob: bytes) -> tuple[dict[str, list[str]], int]:
    """{key: values} of the header lines up to DATA, and the offset of the data after it."""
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
    return header, data_pos


def _pcd_layout(path: PathLike, header: dict[str, list[str]]) -> _PcdLayout:
    """The header's fields checked: the per-field lines agree, sizes are integers, POINTS is
    WIDTH x HEIGHT, every TYPE/SIZE is known and every COUNT positive."""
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
    return _PcdLayout(names, dtypes, counts, points, data_kind)


def _pcd_ascii(path: PathLike, body: bytes, layout: _PcdLayout) -> dict[str, np.ndarray]:
    """DATA ascii: one row of values per point."""
    try:
        rows = [r for r in body.decode("ascii").splitlines() if r.strip()]
    except UnicodeDecodeError:
        raise ValueError(f"{path}: PCD ascii data is not ascii text") from None
    if len(rows) != layout.points:
        raise ValueError(
            f"{path}: PCD ascii data has {len(rows)} rows, POINTS says {layout.points}"
        )
    columns = list(zip(layout.names, layout.dtypes, layout.counts))
    parsed = _parse_ascii_rows(path, rows, columns, "PCD")
    return {layout.names[i]: _native(parsed[i], layout.counts[i]) for i in layout.keep}


def _pcd_binary(path: PathLike, body: bytes, layout: _PcdLayout) -> dict[str, np.ndarray]:
    """DATA binary: row-major records, one per point."""
    record, points = layout.record(), layout.points
    need = points * record.itemsize
    if len(body) < need:
        raise ValueError(
            f"{path}: PCD binary data truncated: {len(body)} bytes, {points} points need {need}"
        )
    rec = np.frombuffer(body, dtype=record, count=points)
    return {layout.names[i]: _native(rec[f"f{i}"], layout.counts[i]) for i in layout.keep}


def _pcd_binary_compressed(
    path: PathLike, body: bytes, layout: _PcdLayout
) -> dict[str, np.ndarray]:
    """DATA binary_compressed: the packed and unpacked sizes (uint32 each), then LZF data that
    unpacks column-major, field after field. The sizes are checked before anything is
    decompressed."""
    record, points = layout.record(), layout.points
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
    keep = layout.keep
    out, offset = {}, 0
    for i, (dt, c) in enumerate(zip(layout.dtypes, layout.counts)):
        column = np.frombuffer(raw, dtype=dt, count=points * c, offset=offset)
        offset += points * c * dt.itemsize
        if i in keep:
            out[layout.names[i]] = _native(column, c)
    return out


_PCD_DECODERS = {
    "ascii": _pcd_ascii,
    "binary": _pcd_binary,
    "binary_compressed": _pcd_binary_compressed,
}


def _native(values: np.ndarray, count: int) -> np.ndarray:
    """(N, count) file-order values -> native byte order, (N,) when count is 1."""
    values = values.reshape(len(values), count).astype(values.dtype.newbyteorder("="))
    return values[:, 0].copy() if count == 1 else values


def write_pcd(
    path: PathLike,
    xyz,
    fields: Optional[Mapping] = None,
    binary: bool = True,
    comment: str = "",
    shape: Optional[tuple[int, int]] = None,
) -> None:
    """Writes a PCD v0.7 cloud: x y z (F4, or F8 for float64 xyz) then ``fields`` in order, each
    (N,) or (N, k) (COUNT k) of a numpy integer or float dtype (bool as U1); e.g. intensity
    uint8 -> U 1, ring uint16 -> U 2, stamp uint64 -> U 8, t float64 -> F 8. ``comment``: one
    more ``#`` header line."""
    xyz = _check_xyz(xyz)
    n = len(xyz)
    width, height = (n, 1) if shape is None else shape
    if width * height != n:
        raise ValueError(f"{path}: WIDTH {width} x HEIGHT {height} is not the {n} points")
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
        f"COUNT {' '.join(counts)}\nWIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\nDATA {'binary' if binary else 'ascii'}\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            f.write(_records(columns).tobytes())
        elif n:
            f.write(_ascii_rows(columns).encode("ascii"))
