"""PLY vertex clouds: ascii, binary_little_endian and binary_big_endian read; ascii and
binary_little_endian written."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Optional

import numpy as np

from ._common import (
    PathLike,
    _ascii_rows,
    _check_fields,
    _check_xyz,
    _header_lines,
    _parse_ascii_rows,
    _records,
)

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
    fmt, elements, data_pos = _ply_header(path, blob)
    at = _ply_vertex_index(path, fmt, elements)
    body = blob[data_pos:]
    if fmt == "ascii":
        return _ply_ascii(path, body, elements, at)
    return _ply_binary(path, body, elements, at, "<" if fmt == "binary_little_endian" else ">")


# One element of a PLY header: [name, count, [(property, dtype), or (property, None) for lists]]
_Element = list


def _ply_header(path: PathLike, blob: bytes) -> tuple[Optional[str], list[_Element], int]:
    """The format, the elements in file order, and the offset of the data after end_header."""
    fmt = None
    elements: list[_Element] = []
    data_pos = 0
    for line, data_pos in _header_lines(path, blob, "end_header", "PLY"):
        words = line.split()
        if not words or words[0] in ("ply", "comment", "obj_info", "end_header"):
            continue
        if words[0] == "format" and len(words) == 3:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            elements.append(_ply_element(path, words))
        elif words[0] == "property" and elements:
            elements[-1][2].append(_ply_property(path, line, words))
        else:
            raise ValueError(f"{path}: PLY header line {line!r} is not understood")
    return fmt, elements, data_pos


def _ply_element(path: PathLike, words: list[str]) -> _Element:
    """``element NAME COUNT``: a new element, no properties yet."""
    try:
        return [words[1], int(words[2]), []]
    except ValueError:
        raise ValueError(
            f"{path}: PLY element {words[1]!r} count {words[2]!r} is not an integer"
        ) from None


def _ply_property(path: PathLike, line: str, words: list[str]) -> tuple[str, Optional[np.dtype]]:
    """``property TYPE NAME`` -> (NAME, dtype); ``property list T T NAME`` -> (NAME, None)."""
    if len(words) == 5 and words[1] == "list":
        return words[4], None
    if len(words) == 3:
        if words[1] not in _PLY_TYPES:
            raise ValueError(f"{path}: PLY property {words[2]!r} has unknown type {words[1]!r}")
        return words[2], np.dtype(_PLY_TYPES[words[1]])
    raise ValueError(f"{path}: PLY header line {line!r} is malformed")


def _ply_vertex_index(path: PathLike, fmt: Optional[str], elements: list[_Element]) -> int:
    """Where the vertex element is among the elements, once the format and it are checked."""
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
    return at


def _ply_ascii(
    path: PathLike, body: bytes, elements: list[_Element], at: int
) -> dict[str, np.ndarray]:
    """format ascii: one row per element instance; the vertex rows follow those before them."""
    _, count, props = elements[at]
    try:
        rows = [r for r in body.decode("ascii").splitlines() if r.strip()]
    except UnicodeDecodeError:
        raise ValueError(f"{path}: PLY ascii data is not ascii text") from None
    first = sum(e[1] for e in elements[:at])
    rows = rows[first : first + count]
    if len(rows) != count:
        raise ValueError(
            f"{path}: PLY ascii data truncated: {len(rows)} vertex rows, header says {count}"
        )
    parsed = _parse_ascii_rows(path, rows, [(p, dt, 1) for p, dt in props], "PLY")
    return {p: values for (p, _), values in zip(props, parsed)}


def _ply_binary(
    path: PathLike, body: bytes, elements: list[_Element], at: int, order: str
) -> dict[str, np.ndarray]:
    """format binary_*_endian: records of fixed size, so the elements before the vertices are
    skipped by their size (which list properties would make variable)."""
    _, count, props = elements[at]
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
