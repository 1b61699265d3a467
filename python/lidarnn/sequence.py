"""Point-cloud sequences as organized frames on one grid: folders (or globs) of KITTI ``.bin``,
PCD, PLY and ``.npy`` scans, and ROS 2 bags of ``sensor_msgs/msg/PointCloud2``.

A sequence's frames share one rings x columns grid, fitted once over its first clouds
(:class:`Grid`), so that the cache, the engines and the scan order apply unchanged. Rows come,
in this order of preference, from the vertical angles given (``vertical_angles``), a ring field
(``ring``, ``laser_id``), the laser order of the points (a KITTI scan stores laser after laser:
the azimuth wraps once per laser), or vertical angles estimated from the elevations; a cloud
that shows no rings at all (solid-state, non-repetitive, merged) gets uniform rows. Columns come
from a ``column`` field, else the azimuth. Points that find no cell (another point took it, out
of the ring range) are counted, never silently lost. The design and its reasons:
docs/sequences.md.
"""

from __future__ import annotations

import glob as _glob
import os
from collections import Counter
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from . import _core, formats
from ._checks import integer, real
from .frame import Frame
from .organize import INTENSITY_FIELDS, _intensity_u8

#: Scan files a folder or glob may hold, read by lidarnn.formats.read_points.
CLOUD_SUFFIXES = (".bin", ".pcd", ".ply", ".npy")

_DEFAULT_PERIOD_S = 0.1
_DEFAULT_FIT_FRAMES = 3

#: Options only point-cloud sequences read: (name, type, default, doc), as the rows of
#: ``_core.options``; the ``sequence:`` section of a run's config (lidarnn.config).
SEQUENCE_OPTIONS = [
    (
        "rings",
        "int",
        None,
        "rows of the grid (default: from a ring field, the laser order, or the elevations)",
    ),
    (
        "columns",
        "int",
        None,
        "columns of the grid (default: from the azimuth step, widened while points collide)",
    ),
    (
        "vertical_angles",
        "list",
        None,
        "the lasers' elevations, deg: a list, or a file with one angle per line",
    ),
    (
        "period_s",
        "float",
        None,
        f"frame period when no stamp is known, and for times from the azimuth, s (default {_DEFAULT_PERIOD_S})",
    ),
    ("fit_frames", "int", _DEFAULT_FIT_FRAMES, "clouds the grid is fitted over"),
]

#: Options of a sequence source (``lidarnn.open(DIR, **options)``), all optional: its own and
#: two it shares with packet sources (the reader's split_deg, topic).
OPTIONS = {
    **{name: doc for name, _, _, doc in SEQUENCE_OPTIONS},
    "split_deg": "azimuth of column 0's left edge, degrees (default 0)",
    "topic": "ROS 2 bags: the PointCloud2 topic (default: found by type)",
}

_RING_FIELDS = ("ring", "laser_id", "laser", "channel")
# Per-point time as the drivers name it: velodyne_pointcloud "time" (float s after the header
# stamp), ouster-ros "t" (uint32 ns after it), rslidar_sdk / Hesai "timestamp" (float64
# absolute s), Livox "offset_time" (ns after it), lidarnn's own "stamp_ns" (absolute ns).
_TIME_FIELDS = ("stamp_ns", "time", "t", "timestamp", "offset_time", "time_stamp")
# A time below this is relative to the cloud's stamp (1e6 s = 11.6 days), above it absolute.
_RELATIVE_LIMIT_S = 1e6
# Past this a time is damaged, not a time: int64 nanoseconds end at 9.22e9 s (the year 2262).
_MAX_TIME_S = 9.2e9
_MAX_STAMP_NS = int(np.iinfo(np.int64).max)
# Clouds read ahead at most while looking for ones to fit the grid on (empty ones are skipped).
_MAX_PENDING = 64
# Rings found from the laser order: at least 8 lasers of at least 100 points each.
_MIN_ORDER_RINGS, _MIN_RING_POINTS = 8, 100
# Rows whose points lie within a quarter of the ring spacing of their angle, below this share
# the elevations show no rings (uniform points lie there half the time).
_MIN_RING_FIT = 0.75
# Uniform rows for ring-less clouds: one per this many degrees of elevation, within bounds.
_UNIFORM_ROW_DEG, _UNIFORM_ROWS = 0.5, (8, 256)
# More dropped points than this share of a frame's valid points is a warning.
DROPPED_WARNING_FRACTION = 0.02


def dropped_fraction(stats: dict) -> float:
    """Share of the usable points read that found no cell (stats: CloudStream.stats())."""
    read = stats["points_in"] - stats["points_invalid"]
    return stats["points_dropped"] / read if read else 0.0


@dataclass
class Cloud:
    """One scan as read (a file, a PointCloud2 message): points, per-point fields, its stamp."""

    xyz: np.ndarray  # float32 (N, 3); N = height * width, row-major
    fields: dict  # every other field: (N,) or (N, k), native byte order
    stamp_ns: int = 0  # 0: unknown (file names, times.txt or point times decide)
    name: str = ""  # file name, or "<topic>@<stamp_ns>" of a bag message
    height: int = 1
    width: int = 0


# ---- sources --------------------------------------------------------------------------------


def _has_glob(text: str) -> bool:
    return any(ch in text for ch in "*?[")


def is_sequence(source) -> bool:
    """A folder of scans (not a ROS 2 bag), a glob, or one .pcd/.ply/.npy scan or KITTI .bin
    (not a raw payload file); a PointCloud2 bag is found by :func:`lidarnn.io.open`."""
    text = os.fspath(source)
    if text.startswith("udp://"):
        return False
    if _has_glob(text) and not Path(text).exists():
        return True
    p = Path(text)
    if p.is_dir():
        return not (p / "metadata.yaml").exists()
    suffix = p.suffix.lower()
    if suffix in (".pcd", ".ply", ".npy"):
        return True
    return suffix == ".bin" and p.is_file() and _looks_like_kitti_scan(p)


# A raw payload file opens with a packet: Velodyne's first block flag, RoboSense MSOP or DIFOP.
_PAYLOAD_MAGIC = (
    b"\xff\xee",
    b"\x55\xaa\x05\x0a\x5a\xa5\x50\xa0",
    b"\xa5\xff\x00\x5a\x11\x11\x55\x55",
)


def _looks_like_kitti_scan(path: Path) -> bool:
    """One .bin file is a KITTI scan (float32 x y z reflectance) unless it opens with a sensor
    packet, or its first points are not points (most not finite, or not 0.1 m to 10 km away):
    the packet reader then says what it is not."""
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if any(head.startswith(m) for m in _PAYLOAD_MAGIC) or len(head) < 16:
        return False
    pts = np.frombuffer(head[: len(head) // 16 * 16], dtype="<f4").reshape(-1, 4)[:, :3]
    with np.errstate(invalid="ignore", over="ignore"):
        r = np.linalg.norm(pts.astype(np.float64), axis=1)
    return bool(np.mean((r > 0.1) & (r < 1e4)) >= 0.5)


def _name_key(path: Path):
    """Name order, numbers compared as numbers (scan_9 before scan_10; 1e9-stamped names)."""
    return [
        (0, float(t), "") if re.fullmatch(r"\d+(\.\d+)?", t) else (1, 0.0, t)
        for t in re.split(r"(\d+(?:\.\d+)?)", path.name)
        if t
    ]


def list_scans(source) -> tuple[list[Path], list[Path]]:
    """(scans in name order, other files ignored) of a folder, glob or single scan. A KITTI
    sequence folder with a ``velodyne/`` sub-folder reads that. Raises lidarnn.Error when no
    scan is found or the scans mix formats."""
    text = os.fspath(source)
    p = Path(text)
    if p.is_file():
        return [p], []
    if p.is_dir():
        if (p / "velodyne").is_dir() and not any(_is_scan(q) for q in p.iterdir()):
            p = p / "velodyne"
        entries = [q for q in p.iterdir() if q.is_file()]
    elif _has_glob(text):
        entries = [Path(q) for q in _glob.glob(text) if Path(q).is_file()]
    else:
        raise _core.Error(f"cannot open point-cloud sequence '{text}': no such file or folder")
    scans = sorted((q for q in entries if _is_scan(q)), key=_name_key)
    ignored = sorted(q for q in entries if not _is_scan(q))
    if not scans:
        raise _core.Error(
            f"'{text}' holds no point-cloud scan ({', '.join(CLOUD_SUFFIXES)}); "
            f"{len(ignored)} other file(s)"
        )
    kinds = Counter(q.suffix.lower() for q in scans)
    if len(kinds) > 1:
        counts = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))
        raise _core.Error(
            f"'{text}' mixes scan formats ({counts}); choose one with a glob, "
            f"e.g. '{Path(text) / ('*' + max(kinds, key=kinds.get))}'"
        )
    return scans, ignored


def _is_scan(path: Path) -> bool:
    return path.suffix.lower() in CLOUD_SUFFIXES and not path.name.startswith(".")


def file_stamps_ns(scans: list[Path]) -> tuple[Optional[np.ndarray], str]:
    """Stamps of a folder's scans: a KITTI ``times.txt`` (seconds, one per scan) in the scans'
    folder or the one above, else numeric file names (a decimal point: seconds; 17 digits or
    more: nanoseconds; 9 or 10 digits: seconds), else None. Returns (stamps, source)."""
    folder = scans[0].parent
    for times in (folder / "times.txt", folder.parent / "times.txt"):
        if times.is_file():
            values = _read_numbers(times)
            if len(values) != len(scans):
                raise _core.Error(f"{times}: {len(values)} stamps for {len(scans)} scans")
            bad = np.flatnonzero(~(np.abs(values) < _MAX_TIME_S))  # NaN too
            if bad.size:
                raise _core.Error(
                    f"{times}: stamp {bad[0] + 1} ({values[bad[0]]}) is not a time "
                    f"in seconds (int64 nanoseconds end at 9.2e9 s)"
                )
            return np.rint(values * 1e9).astype(np.int64), "times.txt"
    stamps = [_stamp_from_name(q.stem) for q in scans]
    if all(s is not None for s in stamps):
        return np.array(stamps, dtype=np.int64), "file names"
    return None, ""


def _comment_stamps_ns(scans: list[Path]) -> tuple[Optional[np.ndarray], str]:
    """The frames' start_ns from the grid comments of lidarnn's own PCD / PLY output (its
    per-point times are relative to it), if every scan has one; else (None, "")."""
    stamps = []
    for q in scans:
        written = formats.read_grid_comment(q)
        if written is None or written.get("start_ns") is None:
            return None, ""
        stamps.append(written["start_ns"])
    return np.array(stamps, dtype=np.int64), "lidarnn grid comment"


def _stamp_from_name(stem: str) -> Optional[int]:
    stamp = None  # 000042: an index, not a time
    if re.fullmatch(r"\d{9,10}\.\d+", stem):
        sec, frac = stem.split(".")
        stamp = int(sec) * 10**9 + int((frac + "000000000")[:9])
    elif re.fullmatch(r"\d{17,20}", stem):
        stamp = int(stem)
    elif re.fullmatch(r"\d{9,10}", stem):
        stamp = int(stem) * 10**9
    # past int64 nanoseconds (9.2e9 s, 20 digits from 9223372036854775808): not a time either
    return stamp if stamp is not None and stamp <= _MAX_STAMP_NS else None


def _read_numbers(path: Path) -> np.ndarray:
    values = []
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise _core.Error(f"{path}: not a text file ({e})") from None
    for n, line in enumerate(text.splitlines(), 1):
        for word in line.replace(",", " ").split():
            try:
                values.append(float(word))
            except ValueError:
                raise _core.Error(f"{path}:{n}: not a number: {word!r}") from None
    return np.array(values, dtype=np.float64)


def read_vertical_angles(value) -> list[float]:
    """A list of angles, or a file of them (one per line or comma-separated, as angle.csv)."""
    if isinstance(value, (str, os.PathLike)):
        angles = _read_numbers(Path(value))
        if angles.size == 0:
            raise _core.Error(f"{value}: no vertical angle in it")
        return angles.tolist()
    return [real("vertical_angles", v) for v in value]


# Reasons kept for the scans that could not be read (all are counted in bad_clouds).
_MAX_PROBLEMS = 100


def _file_clouds(
    scans: list[Path], stamps: Optional[np.ndarray], counters: dict, problems: list[str]
) -> Iterator[Cloud]:
    for i, path in enumerate(scans):
        try:
            xyz, fields = formats.read_points(path)
        except (ValueError, OSError) as e:  # one damaged scan costs that scan only
            counters["bad_clouds"] += 1
            if len(problems) < _MAX_PROBLEMS:
                problems.append(str(e))
            continue
        yield Cloud(xyz, fields, int(stamps[i]) if stamps is not None else 0, path.name)


# ---- per-point fields -----------------------------------------------------------------------


def _field(fields: dict, names) -> Optional[tuple[str, np.ndarray]]:
    for name in names:
        v = fields.get(name)
        if v is not None and np.ndim(v) == 1:
            return name, np.asarray(v)
    return None


def point_stamps_ns(fields: dict, cloud_stamp_ns: int) -> Optional[np.ndarray]:
    """Absolute per-point stamps (int64 ns) from a time field, None without one. Floats are
    seconds, integers nanoseconds; relative times (under 1e6 s) count from the cloud's stamp.
    A damaged time (see :func:`_point_times`) is 0: no time, as for a cell no point reached."""
    return _stamps_from(_point_times(fields), cloud_stamp_ns)


def _stamps_from(times: Optional[tuple], cloud_stamp_ns: int) -> Optional[np.ndarray]:
    """point_stamps_ns of a time field already parsed by _point_times."""
    if times is None:
        return None
    v, usable, absolute = times
    if v.dtype.kind == "f":
        seconds = np.where(usable, v, 0.0).astype(np.float64)
        if absolute:  # split to keep ns resolution (float64 holds ~0.2 us at 1.7e9 s)
            whole = np.floor(seconds)
            ns = whole.astype(np.int64) * 10**9 + np.rint((seconds - whole) * 1e9).astype(np.int64)
        else:
            ns = cloud_stamp_ns + np.rint(seconds * 1e9).astype(np.int64)
    else:
        ns = np.where(usable, v, 0).astype(np.int64)
        if not absolute:
            ns = cloud_stamp_ns + ns
    return np.where(usable, ns, 0)


def _point_times(fields: dict) -> Optional[tuple[np.ndarray, np.ndarray, bool]]:
    """(the time field, where each time is usable, whether the times are absolute), None
    without a time field. The median usable time decides absolute or relative, so that damaged
    points decide nothing; a time is usable when finite, within int64 nanoseconds and on the
    side of _RELATIVE_LIMIT_S its field is."""
    hit = _field(fields, _TIME_FIELDS)
    if hit is None:
        return None
    v = hit[1]
    with np.errstate(invalid="ignore"):  # a signalling NaN (damaged bytes) warns in any cast
        seconds = np.abs(v.astype(np.float64))
    if v.dtype.kind != "f":
        seconds *= 1e-9
    usable = np.isfinite(seconds) & (seconds < _MAX_TIME_S)
    absolute = bool(usable.any() and np.median(seconds[usable]) >= _RELATIVE_LIMIT_S)
    return v, usable & ((seconds >= _RELATIVE_LIMIT_S) == absolute), absolute


def has_absolute_times(fields: dict) -> bool:
    """Whether the per-point times are absolute (they then give the cloud's stamp)."""
    times = _point_times(fields)
    return times is not None and times[2]


def _intensity(fields: dict) -> Optional[np.ndarray]:
    hit = _field(fields, INTENSITY_FIELDS)
    return None if hit is None else hit[1]


def _polar_deg(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(elevation, clockwise azimuth in [0, 360)) of each point, as organize places them."""
    x, y, z = (xyz[:, k].astype(np.float64) for k in range(3))
    elevation = np.degrees(np.arctan2(z, np.hypot(x, y)))
    azimuth = np.mod(np.degrees(np.arctan2(-y, x)), 360.0)
    return elevation, azimuth


def _usable(xyz: np.ndarray) -> np.ndarray:
    return np.isfinite(xyz).all(axis=1) & np.any(xyz != 0, axis=1)


# ---- rings from the data --------------------------------------------------------------------


def _ring_medians(ring: np.ndarray, elevation: np.ndarray, rings: int) -> np.ndarray:
    """Median elevation of each ring value 0..rings-1 (NaN where a ring has no point)."""
    out = np.full(rings, np.nan)
    order = np.argsort(ring, kind="stable")
    r, e = ring[order], elevation[order]
    starts = np.searchsorted(r, np.arange(rings))
    ends = np.searchsorted(r, np.arange(rings), side="right")
    for k in range(rings):
        if ends[k] > starts[k]:
            out[k] = np.median(e[starts[k] : ends[k]])
    return out


def row_angles(xyz: np.ndarray, ring: np.ndarray, rings: int) -> np.ndarray:
    """Each row's median elevation, rows without points filled in from their neighbours (the
    mean spacing past the ends), so that every row has an angle."""
    inside = (ring >= 0) & (ring < rings)
    return _fill_rows(_ring_medians_of(xyz[inside], ring[inside], rings))


def _fill_rows(medians: np.ndarray) -> np.ndarray:
    seen = np.flatnonzero(~np.isnan(medians))
    rows = np.arange(medians.size, dtype=np.float64)
    if seen.size == 0:
        return np.zeros(medians.size)
    if seen.size == 1:
        return np.full(medians.size, medians[seen[0]])
    m = medians[seen]
    spacing = (m[-1] - m[0]) / (seen[-1] - seen[0])
    out = np.interp(rows, seen, m)
    out[rows < seen[0]] = m[0] + (rows[rows < seen[0]] - seen[0]) * spacing
    out[rows > seen[-1]] = m[-1] + (rows[rows > seen[-1]] - seen[-1]) * spacing
    return out


def _ring_fit(elevation: np.ndarray, angles: np.ndarray) -> float:
    """Share of elevations within a quarter of the local spacing of their nearest angle."""
    if angles.size < 2 or elevation.size == 0:
        return 1.0 if angles.size else 0.0
    a = np.sort(angles)
    hi = np.clip(np.searchsorted(a, elevation), 1, a.size - 1)
    lo = hi - 1
    near = np.where(elevation - a[lo] <= a[hi] - elevation, lo, hi)
    spacing = a[hi] - a[lo]
    return float(np.mean(np.abs(elevation - a[near]) <= 0.25 * spacing))


# ---- the grid -------------------------------------------------------------------------------


@dataclass
class Grid:
    """One sequence's grid: rows (their elevations, ascending) and columns, and how each point
    finds its row: "given" / "angles" / "uniform" (the nearest row angle), "field" (a ring
    field, through ``ring_rows``: ring value -> row), "organized" (an organized cloud's own
    row, through ``ring_rows``, and column) or "order" (the laser order, each laser to the row
    nearest its median elevation)."""

    vertical_deg: np.ndarray
    columns: int
    split_deg: float = 0.0
    ring_source: str = "angles"
    ring_field: str = ""
    ring_rows: Optional[np.ndarray] = None
    column_field: bool = False
    start_deg: Optional[float] = None  # "order": where the lasers' sweeps start (clockwise azimuth)
    notes: list = field(default_factory=list)

    @property
    def rings(self) -> int:
        return int(self.vertical_deg.size)

    def describe(self) -> dict:
        return {
            "rings": self.rings,
            "columns": self.columns,
            "ring_source": self.ring_source,
            "sweep_start_deg": self.start_deg,
            "vertical_deg": [round(float(v), 4) for v in self.vertical_deg],
            "split_deg": self.split_deg,
        }

    def fits_organized(self, cloud: Cloud) -> bool:
        """An organized cloud (height > 1) of this grid's own rows x columns."""
        return (
            self.ring_source == "organized"
            and cloud.height == self.ring_rows.size
            and cloud.width == self.columns
            and len(cloud.xyz) == cloud.height * cloud.width
        )

    def rows_of(self, cloud: Cloud) -> Optional[np.ndarray]:
        """int32 row of every point (-1: none), or None for a rule organize applies in C++
        (the nearest angle; the laser order, with ``laser_order``)."""
        if self.ring_source == "organized":
            if not self.fits_organized(cloud):
                return None  # another shape: each point to the nearest row angle
            return np.repeat(self.ring_rows, cloud.width).astype(np.int32)
        if self.ring_source == "field":
            values = indices_within(cloud.fields[self.ring_field], self.ring_rows.size)
            return np.where(values >= 0, self.ring_rows[values], -1).astype(np.int32)
        return None

    def placement(self, cloud: Cloud) -> dict:
        """The keyword arguments of _core.organize placing this cloud's points on the grid."""
        cols = None
        if self.column_field:
            cols = indices_within(cloud.fields["column"], self.columns)
        elif self.fits_organized(cloud):
            cols = np.tile(np.arange(cloud.width, dtype=np.int32), cloud.height)
        # laser order: a cloud not in it (another writer, a damaged scan) places no point, counted
        return {
            "ring": self.rows_of(cloud),
            "column": cols,
            "laser_order": self.ring_source == "order",
            "laser_start_deg": self.start_deg,
        }


def indices_within(values, size: int) -> np.ndarray:
    """int32 index of each point from a ring or column field; -1 (no cell: counted as dropped)
    where a value is no index below ``size`` (NaN, negative, past it, or past int32)."""
    v = np.asarray(values)
    inside = (v >= 0) & (v < size)  # NaN is neither
    out = np.full(v.shape, -1, np.int32)
    out[inside] = v[inside].astype(np.int32)
    return out


def _ring_field_name(fields: dict) -> str:
    hit = _field(fields, _RING_FIELDS)
    return hit[0] if hit is not None and hit[1].dtype.kind in "iu" else ""


def fit_grid(
    clouds: list[Cloud],
    rings: Optional[int] = None,
    columns: Optional[int] = None,
    vertical_angles=None,
    split_deg: float = 0.0,
) -> Grid:
    """The grid of a sequence from its first clouds (see the module docstring)."""
    ring_field = _ring_field_name(clouds[0].fields) if clouds else ""
    if vertical_angles is not None:
        angles = np.sort(np.asarray(read_vertical_angles(vertical_angles), dtype=np.float64))
        if rings is not None and rings != angles.size:
            raise _core.Error(f"rings={rings} but {angles.size} vertical angles were given")
        grid = Grid(angles, 0, split_deg, "given")
    elif clouds and _organized(clouds[0]) and columns is None:
        return _grid_from_organized(clouds[0], split_deg)
    elif ring_field:
        grid = _grid_from_ring_field(clouds, ring_field, split_deg, rings)
    elif (order := _grid_from_order(clouds, split_deg)) is not None:
        grid = order
    else:
        xyz = (
            np.concatenate([c.xyz[_usable(c.xyz)] for c in clouds]) if clouds else np.zeros((0, 3))
        )
        grid = _grid_from_elevations(_polar_deg(xyz)[0], rings, split_deg)
    if rings is not None and grid.rings != rings and grid.ring_source in ("field", "order"):
        grid.notes.append(f"rings={rings} given, the data shows {grid.rings} ({grid.ring_source})")
    grid.column_field = bool(clouds) and "column" in clouds[0].fields and columns is not None
    if columns is not None:
        grid.columns = integer("columns", columns)
    elif clouds:
        grid.columns = _fit_columns(clouds[0], grid)
        if grid.ring_source == "uniform":
            grid.columns = _bounded_columns(grid, len(clouds[0].xyz))
    if grid.rings == 0 or grid.columns == 0:
        raise _core.Error(
            f"no grid fits the first {len(clouds)} cloud(s): no usable point "
            f"(finite, not at the origin) to place"
        )
    return grid


# Rows of its own choosing hold a ring-less cloud at up to this many cells per point: fewer
# columns than 1 % collisions would ask for on a sparse cloud (a 190-point cloud asked for the
# 2^23-cell limit, 250 MB a frame), each lost point counted.
_MAX_CELLS_PER_POINT = 32


def _bounded_columns(grid: Grid, points: int) -> int:
    cap = max(360, _MAX_CELLS_PER_POINT * points // max(grid.rings, 1))
    if grid.columns > cap:
        grid.notes.append(
            f"{grid.columns} columns would keep 99 % of the points; {cap} "
            f"({_MAX_CELLS_PER_POINT} cells a point) used"
        )
    return min(grid.columns, cap)


def _organized(cloud: Cloud) -> bool:
    return cloud.height > 1 and cloud.width > 0 and len(cloud.xyz) == cloud.height * cloud.width


def _grid_from_organized(cloud: Cloud, split_deg: float) -> Grid:
    """An organized cloud (PointCloud2 height > 1: ouster-ros, lidarnn's own) is its grid: its
    rows, ordered by their points' median elevation, and its columns."""
    row_of_point = np.repeat(np.arange(cloud.height), cloud.width)
    medians = _ring_medians_of(cloud.xyz, row_of_point, cloud.height)
    rows, angles = _rows_by_elevation(medians, keep_unseen=True)
    return Grid(angles, cloud.width, split_deg, "organized", ring_rows=rows)


def _rows_by_elevation(medians: np.ndarray, keep_unseen: bool) -> tuple[np.ndarray, np.ndarray]:
    """(row of each ring value, the rows' angles ascending) from each value's median elevation
    (NaN: no point). Monotonic elevations map to rows directly, reversed when they fall (ouster's
    ring 0 is its top beam), a ring without points keeping its row between its neighbours;
    interleaved ones (laser ids) are sorted, and a ring without points gets the last rows
    (``keep_unseen``) or none (-1: its points, if any come, are counted as dropped)."""
    n = medians.size
    seen = ~np.isnan(medians)
    m = medians[seen]
    if m.size >= 2 and np.all(np.diff(m) < 0):
        return (n - 1 - np.arange(n)).astype(np.int32), np.sort(_fill_rows(medians))
    if (m.size >= 2 and np.all(np.diff(m) > 0)) or (keep_unseen and m.size < 2):
        return np.arange(n, dtype=np.int32), np.sort(_fill_rows(medians))
    rows = np.full(n, -1, np.int32)
    if keep_unseen:
        rows[np.argsort(np.where(seen, medians, np.inf), kind="stable")] = np.arange(n)
        return rows, np.sort(_fill_rows(medians))
    order = np.flatnonzero(seen)[np.argsort(m, kind="stable")]
    rows[order] = np.arange(order.size, dtype=np.int32)
    return rows, np.sort(m)


def _ring_medians_of(xyz: np.ndarray, ring: np.ndarray, rings: int) -> np.ndarray:
    ok = _usable(xyz)
    return _ring_medians(ring[ok], _polar_deg(xyz[ok])[0], rings)


def _grid_from_ring_field(
    clouds: list[Cloud], name: str, split_deg: float, rings: Optional[int] = None
) -> Grid:
    """Rows from a ring field, ordered by elevation (drivers disagree on ring 0: velodyne's is
    the lowest laser, ouster-ros' the highest; see _rows_by_elevation): a ring value first seen
    after the first clouds keeps its row when the rings are monotonic, else finds none."""
    values, elevations = [], []
    for c in clouds:
        ok = _usable(c.xyz)
        values.append(np.asarray(c.fields[name])[ok].astype(np.int64))
        elevations.append(_polar_deg(c.xyz[ok])[0])
    v, e = np.concatenate(values), np.concatenate(elevations)
    v_ok = v >= 0
    v, e = v[v_ok], e[v_ok]
    top = max(int(v.max()) + 1 if v.size else 0, rings or 0)
    if top > 4096:
        raise _core.Error(f"ring field {name!r} holds ring {top - 1}: not a ring index")
    rows, angles = _rows_by_elevation(_ring_medians(v, e, top), keep_unseen=False)
    return Grid(angles, 0, split_deg, "field", name, rows)


def _grid_from_order(clouds: list[Cloud], split_deg: float) -> Optional[Grid]:
    """Rows from the laser order of the first cloud, each laser at its median elevation; None
    unless the order shows lasers at distinct elevations, most points nearer their own laser's
    than any other's (a merged cloud repeats each laser at almost the same elevation)."""
    if not clouds:
        return None
    xyz = np.ascontiguousarray(clouds[0].xyz, dtype=np.float32)
    order = _core.rows_from_laser_order(xyz, [])
    if order["row"] is None:
        return None
    medians = np.asarray(order["median_deg"])
    m = np.sort(medians[~np.isnan(medians)])
    if m.size < _MIN_ORDER_RINGS or np.any(np.diff(m) <= 0):
        return None  # two lasers at one elevation: not laser order after all
    ok = _usable(xyz) & (order["row"] >= 0)
    elevation = _polar_deg(xyz[ok])[0]
    own = np.abs(elevation - medians[order["row"][ok]])
    hi = np.clip(np.searchsorted(m, elevation), 1, m.size - 1)
    nearest = np.minimum(np.abs(elevation - m[hi - 1]), np.abs(elevation - m[hi]))
    if np.mean(own <= nearest + 1e-9) < 0.5:
        return None
    return Grid(m, 0, split_deg, "order", start_deg=float(order["start_deg"]))


def _grid_from_elevations(elevation: np.ndarray, rings: Optional[int], split_deg: float) -> Grid:
    """Vertical angles estimated from the elevation histogram (organize's estimator), or uniform
    rows when the elevations show no rings."""
    angles = np.asarray(
        _core.estimate_vertical_deg(
            np.ascontiguousarray(elevation, np.float64),
            0 if rings is None else integer("rings", rings),
        )
    )
    fit = _ring_fit(elevation, angles)
    if rings is not None or fit >= _MIN_RING_FIT:
        return Grid(angles, 0, split_deg, "angles")
    lo, hi = (float(elevation.min()), float(elevation.max())) if elevation.size else (0.0, 0.0)
    n = int(np.clip(round((hi - lo) / _UNIFORM_ROW_DEG), *_UNIFORM_ROWS))
    step = (hi - lo) / n if hi > lo else 1.0
    grid = Grid(lo + (np.arange(n) + 0.5) * step, 0, split_deg, "uniform")
    grid.notes.append(
        f"the elevations show no rings (only {fit:.0%} of the points near "
        f"{angles.size} estimated angles): {n} uniform rows"
    )
    return grid


def _fit_columns(cloud: Cloud, grid: Grid) -> int:
    """Columns estimated on the first cloud with its rows placed (organize's estimator: the
    firing step, widened while points collide; the fewest columns under 1 % collisions when
    the points carry no firing order)."""
    xyz = np.ascontiguousarray(cloud.xyz, dtype=np.float32)
    place = {**grid.placement(cloud), "column": None}
    res = _core.organize(xyz, grid.vertical_deg.tolist(), 0, 0, grid.split_deg, **place)
    return int(res["columns"])


# ---- projection -----------------------------------------------------------------------------


def project(
    cloud: Cloud, grid: Grid, index: int, period_ns: int, times: Optional[tuple] = None
) -> Frame:
    """One cloud on the sequence grid, as a Frame; meta counts what found no cell. ``times``:
    the cloud's time field as _point_times parsed it, if the caller did already."""
    xyz = np.ascontiguousarray(cloud.xyz, dtype=np.float32)
    n = len(xyz)
    stamps = _stamps_from(
        times if times is not None else _point_times(cloud.fields), cloud.stamp_ns
    )
    # a spinning sensor's cloud without times gets them from the azimuth (not a ring-less one)
    from_azimuth = stamps is None and grid.ring_source != "uniform"
    res = _core.organize(
        xyz,
        grid.vertical_deg.tolist(),
        0,
        grid.columns,
        grid.split_deg,
        **grid.placement(cloud),
        azimuth_period_ns=period_ns if from_azimuth else 0,
        azimuth_start_ns=cloud.stamp_ns,
    )
    src = res["source_index"]
    filled = src >= 0
    placed_from = src[filled]
    time_source = "field" if stamps is not None else "azimuth" if from_azimuth else ""
    start = cloud.stamp_ns
    if from_azimuth:
        grid_stamp = res["stamp_ns"]
    else:
        grid_stamp = np.zeros(src.shape, np.int64)
        if stamps is not None:
            grid_stamp[filled] = stamps[placed_from]
    if stamps is not None and not start:  # absolute point times: the earliest known one
        known = grid_stamp[filled]
        known = known[known != 0]
        start = int(known.min()) if known.size else 0
    grid_intensity = np.zeros(src.shape, np.uint8)
    values = _intensity(cloud.fields)
    if values is not None:
        grid_intensity[filled] = _intensity_u8(np.asarray(values)[placed_from], placed_from.size)
    invalid = int(res["invalid"])
    placed = int(placed_from.size)
    meta = {
        "complete": True,
        "stamp_ns": int(start),
        "end_stamp_ns": int(start + period_ns),
        "ring_source": grid.ring_source,
        "source": cloud.name,
        "points_in": n,
        "points_invalid": invalid,
        "points_dropped": int(n - invalid - placed),
        "collisions": int(res["collisions"]),
        "time_source": time_source,
    }
    return Frame(
        xyz=res["xyz"],
        valid=res["valid"].view(bool),
        intensity=grid_intensity,
        stamp_ns=grid_stamp,
        sensor="organized",
        index=index,
        vertical_deg=np.asarray(grid.vertical_deg, np.float64),
        stamp_source={"field": "sensor", "azimuth": "azimuth"}.get(time_source, "none"),
        split_deg=grid.split_deg,
        column_step_deg=360.0 / grid.columns,
        meta=meta,
        start_ns=meta["stamp_ns"],
        end_ns=meta["end_stamp_ns"],
        complete=meta["complete"],
    )


# ---- the stream -----------------------------------------------------------------------------


class CloudStream:
    """An iterable of ``Frame``s over a point-cloud sequence (folder, glob, scan file or
    PointCloud2 bag), one grid for all, with the counters in ``stats()`` (the interface of
    :class:`lidarnn.io.Stream`)."""

    def __init__(
        self,
        source,
        rings: Optional[int] = None,
        columns: Optional[int] = None,
        vertical_angles=None,
        split_deg: float = 0.0,
        period_s: Optional[float] = None,
        topic: Optional[str] = None,
        fit_frames: int = _DEFAULT_FIT_FRAMES,
        bag: bool = False,
    ):
        self.source = os.fspath(source)
        self._rings = None if rings is None else integer("rings", rings)
        self._columns = None if columns is None else integer("columns", columns)
        if self._columns is not None and self._columns < 1:
            raise _core.Error(f"columns must be >= 1, got {columns}")
        self._vertical = vertical_angles
        self._split = real("split_deg", split_deg)
        period = _DEFAULT_PERIOD_S if period_s is None else real("period_s", period_s)
        if not period > 0:
            raise _core.Error(f"period_s must be > 0, got {period_s}")
        self._period_ns = int(round(period * 1e9))
        self._fit_frames = max(1, integer("fit_frames", fit_frames))
        self.counters = {
            "frames": 0,
            "points": 0,
            "points_in": 0,
            "points_invalid": 0,
            "points_dropped": 0,
            "collisions": 0,
            "bad_clouds": 0,
            "ignored_files": 0,
            "frames_over_dropped": 0,
        }
        self.problems: list[str] = []
        self.grid: Optional[Grid] = None
        self._pending: list[Cloud] = []
        self._lock = threading.Lock()
        self._frames_left: Optional[Iterator[Frame]] = None
        self._bag = None
        if bag:
            from .pointcloud2 import CloudBag

            self._bag = CloudBag(self.source, topic)
            self.stamp_source = "header"
            self._clouds = iter(self._bag)
        else:
            if topic is not None:
                raise TypeError("option 'topic' applies to ROS 2 bags only")
            scans, ignored = list_scans(self.source)
            self.counters["ignored_files"] = len(ignored)
            written = formats.read_grid_comment(scans[0])  # lidarnn's own decode output
            if written and self._columns is None and self._vertical is None:
                self._rings = self._rings or written["rings"]
                self._columns = written["columns"]
                self._split = split_deg or written["split_deg"]
            stamps, self.stamp_source = file_stamps_ns(scans)
            if stamps is None and written and written.get("start_ns") is not None:
                stamps, self.stamp_source = _comment_stamps_ns(scans)
            if period_s is None and stamps is not None and len(stamps) > 1:
                measured = int(np.median(np.diff(stamps)))
                self._period_ns = measured if measured > 0 else self._period_ns
            self._scans = len(scans)
            self._clouds = _file_clouds(scans, stamps, self.counters, self.problems)

    @property
    def sensor(self) -> str:
        return "organized"

    def progress(self) -> Optional[float]:
        """The share of the scan files read (0-1); None for a bag."""
        if self._bag is not None or not self._scans:
            return None
        return min(1.0, (self.counters["frames"] + self.counters["bad_clouds"]) / self._scans)

    def _prefetch(self) -> None:
        """Reads the first clouds until fit_frames of them hold points (empty ones, as a sensor
        starting up sends, are kept as frames but fit nothing), at most _MAX_PENDING clouds."""
        pending, fit = [], []
        for cloud in self._clouds:
            pending.append(cloud)
            if _usable(cloud.xyz).any():
                fit.append(cloud)
            if len(fit) == self._fit_frames or len(pending) == _MAX_PENDING:
                break
        self._pending = pending
        if not pending:
            return
        if not fit:
            raise _core.Error(
                f"{self.describe()}: none of the first {len(pending)} clouds holds "
                f"a usable point (finite, not at the origin): no grid to fit"
            )
        try:
            self.grid = fit_grid(fit, self._rings, self._columns, self._vertical, self._split)
        except _core.Error as e:
            raise _core.Error(f"{self.describe()}: {e}") from None

    def __iter__(self) -> Iterator[Frame]:
        """The frames, once; several threads may iterate at once, each frame going to exactly
        one of them (one lock around reading and projecting, as lidarnn.io.Stream does)."""
        while True:
            with self._lock:
                if self._frames_left is None:
                    self._frames_left = self._frames()
                frame = next(self._frames_left, None)
            if frame is None:
                return
            yield frame

    def _frames(self) -> Iterator[Frame]:
        if self.grid is None:
            self._prefetch()  # the grid is fitted over the first clouds, then they are framed
        pending, self._pending = self._pending, []
        for cloud in pending:
            yield self._frame(cloud)
        for cloud in self._clouds:
            yield self._frame(cloud)

    def _frame(self, cloud: Cloud) -> Frame:
        index = self.counters["frames"]
        times = _point_times(cloud.fields)  # parsed once: it decides the stamp, then places
        if not cloud.stamp_ns:
            if times is not None and times[2]:  # absolute point times
                self.stamp_source = self.stamp_source or "point times"
            else:  # no time anywhere: the stated period
                cloud.stamp_ns = index * self._period_ns
                self.stamp_source = self.stamp_source or "period"
        f = project(cloud, self.grid, index, self._period_ns, times)
        c = self.counters
        c["frames"] += 1
        c["points"] += f.num_valid
        for k in ("points_in", "points_invalid", "points_dropped", "collisions"):
            c[k] += f.meta[k]
        if dropped_fraction(f.meta) > DROPPED_WARNING_FRACTION:
            c["frames_over_dropped"] += 1
        return f

    def stats(self) -> dict:
        st = dict(self.counters)
        if self._bag is not None:
            st["bag_bad_messages"] = self._bag.counters.get("bag_bad_messages", 0)
            st["truncated_file"] = self._bag.counters.get("truncated_file", 0)
        st["malformed"] = st["bad_clouds"] + st.get("bag_bad_messages", 0)
        return st

    def info(self) -> dict:
        d = {"period_s": self._period_ns * 1e-9, "stamp_source": self.stamp_source}
        if self.grid is not None:
            d.update(self.grid.describe())
            d["notes"] = list(self.grid.notes)
        if self._bag is not None:
            d["topic"] = self._bag.topic
            if self._bag.truncation:
                d["truncation"] = self._bag.truncation
        return d

    def describe(self) -> str:
        if self._bag is not None:
            return f"PointCloud2 bag '{self.source}' topic {self._bag.topic}"
        return f"point-cloud sequence '{self.source}' ({self._scans} scans)"
