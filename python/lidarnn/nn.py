"""Nearest-neighbour search over organized base frames.

``NearestNeighbors(bases, poses, engine=...)`` builds one engine over up to n base frames with
their poses ``T_world_base``; ``.query(points_world, k)`` returns, per query, the k nearest base
points. Every float engine computes a candidate's squared distance in float64 in the world frame
with the same operations, and ties go to the lowest (base, index), index = ring * columns +
column, so engines agree bit for bit where they are exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from . import _core
from ._checks import integer, real
from ._compat import renamed_kwargs, warn_renamed
from .frame import Frame

ENGINES = tuple(_core.engines())  # the default first; one list, in the core (nn/registry.cpp)
METHODS = ENGINES  # the old name, kept for one release


@dataclass
class NNResult:
    """Per query (N) and neighbour (k): ``sq_dist_m2`` (inf if none), ``base`` and ``index``
    (-1 if none), ``found``; ``computations`` (N,) distance computations; ``query_ms``."""

    sq_dist_m2: np.ndarray
    base: np.ndarray
    index: np.ndarray
    found: np.ndarray
    computations: np.ndarray
    query_ms: float
    # the query state (the exact engine's carry): what a hinted query kept for the next one of
    # these points
    carry: object = field(default=None, repr=False, compare=False)

    @property
    def sq_dist(self) -> np.ndarray:
        """Deprecated name of ``sq_dist_m2``."""
        warn_renamed("NNResult.sq_dist", "sq_dist_m2", "NNResult", stacklevel=2)
        return self.sq_dist_m2

    def cell(self, columns: int) -> tuple[np.ndarray, np.ndarray]:
        """(ring, column) of each neighbour (-1 where none)."""
        ring = np.where(self.index >= 0, self.index // columns, -1)
        col = np.where(self.index >= 0, self.index % columns, -1)
        return ring, col


def _pose(p) -> np.ndarray:
    m = np.ascontiguousarray(np.asarray(p, dtype=np.float64))
    if m.shape != (4, 4):
        raise _core.Error(f"a pose must be a 4 x 4 matrix T_world_base, got shape {m.shape}")
    return m


class NearestNeighbors:
    """One NN engine over base frames.

    Thread safety: queries only read the engine, so any number of threads may call ``query`` /
    ``query_frame`` on one object at once (the GIL is released; each call runs in parallel with
    the others). A hinted query's ``carry`` is written by that query: one carry serves one thread
    at a time (a second concurrent query with it raises ``lidarnn.Error``).

    Args:
        bases: ``Frame``s (organized grids); their ``xyz`` is in each base's sensor frame.
        poses: 4 x 4 ``T_world_base`` per base (default identity).
        engine: "exact" (the default: scan-order leaves in a box tree, equals the oracle), "paper" (HA-BFNN:
            NNT + look-ahead), "kdtree" (nanoflann), "brute" (the float64 oracle).
        max_distance_m: cut-off: no neighbour beyond it is returned.
        nnt_m: the paper engine's early-stop threshold in metres (not a cut-off).
        lookahead: the paper engine's candidates checked after the first NNT hit (default 50).
        threads: worker threads for queries (results do not depend on it).
        carry_margin_m: > 0: a hinted exact query keeps the base points up to this far beyond
            each neighbour (from the leaves its walk reached) for the next hinted query (see ``query``). It pays for sparse
            queries (a subsampled frame: the odometry's ICP uses it), not for whole scans, whose
            neighbouring queries already share their walks (measured: 20 % slower on the bench's
            ICP series), hence off by default. Answers do not depend on it.

    ``method``, ``max_distance`` and ``nnt`` are the deprecated names of ``engine``,
    ``max_distance_m`` and ``nnt_m``.
    """

    def __init__(
        self,
        bases: Sequence[Frame],
        poses: Optional[Sequence] = None,
        engine: Optional[str] = None,
        max_distance_m: Optional[float] = None,
        nnt_m: Optional[float] = None,
        lookahead: int = 50,
        threads: int = 1,
        carry_margin_m: float = 0.0,
        **deprecated,
    ):
        old = renamed_kwargs(
            deprecated,
            {"method": "engine", "max_distance": "max_distance_m", "nnt": "nnt_m"},
            "NearestNeighbors",
            frozenset(
                k
                for k, v in (
                    ("engine", engine),
                    ("max_distance_m", max_distance_m),
                    ("nnt_m", nnt_m),
                )
                if v is not None
            ),
        )
        engine = old.get("engine", engine or "exact")
        max_distance_m = old.get("max_distance_m", max_distance_m)
        nnt_m = old.get("nnt_m", nnt_m)
        if engine not in ENGINES:
            raise _core.Error(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
        bases = list(bases)
        if not bases:
            raise _core.Error("at least one base frame is needed")
        if poses is None:
            poses = [np.eye(4)] * len(bases)
        poses = list(poses)
        if len(poses) != len(bases):
            raise _core.Error(f"{len(bases)} bases but {len(poses)} poses")
        self.engine = engine
        self.carry_margin_m = real("carry_margin_m", carry_margin_m)
        self.shapes = [b.shape for b in bases]
        self.max_distance_m = (
            float("inf") if max_distance_m is None else real("max_distance_m", max_distance_m)
        )
        self.nnt_m = 0.0 if nnt_m is None else real("nnt_m", nnt_m)
        self.lookahead = integer("lookahead", lookahead, 0)
        self.threads = integer("threads", threads, 1)
        _core.check_query_options(self._options(1))  # bad settings fail here, not at a query
        build = _core.BuildOptions()
        build.nnt_m = self.nnt_m
        build.lookahead = self.lookahead
        _core.check_build_options(build)
        args = [(*b.grid_arrays()[:2], _pose(p)) for b, p in zip(bases, poses)]
        self._nn = _core.NN(engine, args, build)

    def _options(self, k) -> "_core.QueryOptions":
        """Fresh options for one call: nothing per call lives in this shared object, so threads
        querying it at once cannot see each other's ``k``."""
        o = _core.QueryOptions()
        o.k = integer("k", k)
        o.max_distance_m = self.max_distance_m
        o.threads = integer("threads", self.threads)
        return o  # the core checks it

    @property
    def method(self) -> str:
        """Deprecated name of ``engine``."""
        warn_renamed("NearestNeighbors.method", "engine", "NearestNeighbors", stacklevel=2)
        return self.engine

    @property
    def build_ms(self) -> float:
        """Time to build the engine (copying the bases included), ms."""
        return self._nn.build_ms

    @property
    def points(self) -> int:
        """Valid base points searched."""
        return self._nn.points

    def query(self, points_world, k: int = 1, hint: Optional[NNResult] = None) -> NNResult:
        """The k nearest base points of each query point ((N, 3), world frame, metres).

        ``hint``: an earlier result for the same N points (e.g. the previous ICP iteration's);
        the exact engine starts each query's walk at that neighbour, which makes the walk short
        when the points moved little; with ``carry_margin_m`` it also keeps the base points near
        each neighbour in the result (``carry``), from which the next query hinted by this result
        answers the points that moved little. The answer never depends on either; other engines ignore them.
        """
        q = np.ascontiguousarray(np.asarray(points_world, dtype=np.float64))
        if q.ndim != 2 or q.shape[1] != 3:
            raise _core.Error(f"points must have shape (N, 3), got {q.shape}")
        opts = self._options(k)
        if hint is None:
            return NNResult(**self._nn.query(q, opts))
        hb = np.ascontiguousarray(np.asarray(hint.base)[:, 0], dtype=np.int32)
        hi = np.ascontiguousarray(np.asarray(hint.index)[:, 0], dtype=np.int32)
        if hb.shape[0] != q.shape[0]:
            raise _core.Error(f"hint is for {hb.shape[0]} points, the query has {q.shape[0]}")
        carry = hint.carry
        if carry is None and self.engine == "exact" and self.carry_margin_m > 0:
            carry = _core.QueryState()
            carry.margin_m = self.carry_margin_m
        return NNResult(**self._nn.query_hinted(q, opts, hb, hi, carry), carry=carry)

    def query_frame(self, frame: Frame, pose=None, k: int = 1) -> NNResult:
        """Every cell of ``frame`` (its sensor-frame ``xyz``) moved by ``pose`` (T_world_query).

        Rows are the frame's cells (ring * columns + column); invalid cells find nothing and cost
        nothing. The paper engine starts each cell at its own storage position in every base
        (frames start at the same azimuth, so no sorting); the others search the same points.
        """
        T = _pose(np.eye(4) if pose is None else pose)
        opts = self._options(k)
        xyz, valid, _ = frame.grid_arrays()
        return NNResult(**self._nn.query_frame(xyz, valid, T, opts))
