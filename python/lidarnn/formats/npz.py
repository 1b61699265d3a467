"""lidarnn frames as npz (one frame, or an archive of frames), and npz archives read member by
member within MAX_ARRAY_BYTES."""

from __future__ import annotations

import json
import zipfile

import numpy as np

from ..frame import Frame
from ._common import _NUMPY_ERRORS, MAX_ARRAY_BYTES, PathLike

_FRAME_KEY = "lidarnn_frame"  # npz format version
_FRAME_VERSION = 1
_GRIDS = ("xyz", "valid", "intensity", "stamp_ns")
_OPTIONAL = ("raw_distance", "azimuth_cdeg", "channel_of_ring", "vertical_deg", "horizontal_deg")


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
            prefix + "start_ns": np.array(frame.start_ns, dtype=np.int64),
            prefix + "end_ns": np.array(frame.end_ns, dtype=np.int64),
            prefix + "complete": np.array(bool(frame.complete)),
        }
    )
    if not prefix.endswith("second_"):
        if not prefix:
            out[_FRAME_KEY] = np.array(_FRAME_VERSION)
        if frame.second is not None:
            out.update(_frame_arrays(frame.second, prefix + "second_"))
    return out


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
            **_times(a, prefix),
        )
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: frame npz is inconsistent ({e})") from None
    if not prefix.endswith("second_") and prefix + "second_xyz" in a:
        frame.second = _frame_from_arrays(path, a, prefix + "second_")
    return frame


def _times(a: _Npz, prefix: str) -> dict:
    """start_ns, end_ns and complete where the file has them (without them, Frame takes them from
    meta)."""
    out = {}
    for key, kind in (("start_ns", int), ("end_ns", int), ("complete", bool)):
        if prefix + key in a:
            out[key] = kind(a[prefix + key])
    return out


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
