"""What the point-cloud formats share: the size limit, ascii header and row parsing, the checks of
xyz and fields a writer is given, and row-major records."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Optional, Union

import numpy as np

PathLike = Union[str, os.PathLike]

#: Most bytes of array data one file may expand to (npz members read, PCD binary_compressed),
#: checked against the sizes the file declares before decompressing: a 1 MB npz can declare a
#: gigabyte of zeros. 512 MiB hold an archive of 340 RS-Helios frames (1.5 MB each) or a cloud
#: of 40 M points; past it a file is refused with this name in the message.
MAX_ARRAY_BYTES = 512 << 20

# Longest value an ascii PCD/PLY row may hold: float64 needs 24 characters to round-trip. numpy
# sizes its string table by the longest value, so one long word would cost that much per value.
_MAX_VALUE_CHARS = 64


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


# the numpy dtypes a field may have, by PCD TYPE and SIZE (PLY takes a subset)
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


# numpy's .npy / .npz readers (and zipfile, zlib under them) raise many types on bad bytes;
# fuzz_formats.py found EOFError (a cut header), tokenize.TokenError (its header parser) and
# NotImplementedError (zipfile: an unknown version), besides ValueError and BadZipFile. These
# try blocks hold only those library calls, so every Exception there is the file's fault and
# becomes a ValueError naming the file and the original type.
_NUMPY_ERRORS = (Exception,)
