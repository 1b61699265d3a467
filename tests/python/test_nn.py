"""NN engines against the float64 oracle (DEVELOPERS.md exactness rule), ties, cut-offs, threads,
bad input. Frames come from the simulator, so they have holes, collisions and real geometry."""

from __future__ import annotations

import numpy as np
import pytest

import lidarnn
from lidarnn.sim import simulate

EXACT = ["brute", "kdtree", "exact"]


def rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def pose(tx=0.0, ty=0.0, tz=0.0, yaw=0.0):
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = [tx, ty, tz]
    return T


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    p = tmp_path_factory.mktemp("nn") / "seq.pcap"
    simulate(p, frames=6, seed=8, speed_mps=6.0, yaw_rate_dps=15.0)
    return list(lidarnn.open(p))[:6]


def oracle(bases, poses, q, k, max_distance=None):
    """float64 brute force in numpy: (sq_dist, base, index) sorted by (d, base, index)."""
    pts, bid, idx = [], [], []
    for b, (f, T) in enumerate(zip(bases, poses)):
        cells = np.flatnonzero(f.valid.ravel())
        p = f.xyz.reshape(-1, 3)[cells].astype(np.float64)
        pts.append(p @ T[:3, :3].T + T[:3, 3])
        bid.append(np.full(len(cells), b))
        idx.append(cells)
    pts, bid, idx = np.concatenate(pts), np.concatenate(bid), np.concatenate(idx)
    out_d = np.full((len(q), k), np.inf)
    for i, x in enumerate(q):
        d = ((pts - x) ** 2).sum(1)
        if max_distance is not None:
            d = np.where(d <= max_distance**2, d, np.inf)
        cand = np.flatnonzero(d <= np.partition(d, k - 1)[k - 1])  # the k smallest and ties
        order = cand[np.lexsort((idx[cand], bid[cand], d[cand]))][:k]
        out_d[i] = d[order]
    return out_d


def check_exact(res, ref_d):
    """DEVELOPERS.md: each returned sq distance equals the oracle's within 1e-9 m^2 + 1e-6 rel."""
    found = np.isfinite(ref_d)
    assert np.array_equal(res.found.astype(bool), found)
    tol = 1e-9 + 1e-6 * ref_d[found]
    assert np.all(np.abs(res.sq_dist_m2[found] - ref_d[found]) <= tol)


def queries(frame, T, n, seed):
    rng = np.random.default_rng(seed)
    p = frame.points().astype(np.float64)
    p = p[rng.choice(len(p), n, replace=False)]
    return p @ T[:3, :3].T + T[:3, 3]


@pytest.mark.parametrize("method", EXACT)
@pytest.mark.parametrize("k,max_distance", [(1, None), (5, None), (1, 0.5), (5, 2.0)])
def test_engines_equal_oracle(frames, method, k, max_distance):
    bases, qf = frames[:5], frames[5]
    poses = [pose(0.6 * i, 0.1 * i, 0.0, 1.5 * i) for i in range(5)]
    q = queries(qf, pose(0.4, -0.3, 0.05, 20.0), 300, seed=1)
    nn = lidarnn.NearestNeighbors(bases, poses, engine=method, max_distance_m=max_distance)
    r = nn.query(q, k=k)
    check_exact(r, oracle(bases, poses, q, k, max_distance))
    assert r.sq_dist_m2.shape == (300, k) and r.computations.shape == (300,)


def test_engines_agree_bit_for_bit(frames):
    bases = frames[:3]
    poses = [pose(yaw=y) for y in (0, 90, 180)]
    q = queries(frames[4], pose(2.0, 1.0, 0.0, 170.0), 2000, seed=2)
    a = lidarnn.NearestNeighbors(bases, poses, engine="brute").query(q, k=3)
    b = lidarnn.NearestNeighbors(bases, poses, engine="kdtree").query(q, k=3)
    for f in ("sq_dist_m2", "base", "index", "found"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_ties_go_to_lowest_base_and_index(frames):
    f = frames[0]
    # the same frame twice with the same pose: every query ties across bases -> base 0 wins
    nn = lidarnn.NearestNeighbors([f, f], engine="kdtree")
    q = f.points()[:500].astype(np.float64)
    for m in EXACT:
        r = lidarnn.NearestNeighbors([f, f], engine=m).query(q, k=2)
        assert (
            np.all(r.sq_dist_m2[:, 0] == 0)
            and np.all(r.base[:, 0] == 0)
            and np.all(r.base[:, 1] == 1)
        )
        assert np.array_equal(r.index[:, 0], r.index[:, 1])
    assert nn.points == 2 * f.num_valid


def test_hints_speed_up_the_next_iteration_but_never_change_the_answer(frames):
    bases, poses = frames[:3], [pose(), pose(1.0, 0.2, 0.0, 3.0), pose(2.0, 0.4, 0.0, 6.0)]
    nn = lidarnn.NearestNeighbors(bases, poses, engine="exact", max_distance_m=1.0)
    brute = lidarnn.NearestNeighbors(bases, poses, engine="brute", max_distance_m=1.0)
    q0 = queries(frames[3], pose(2.9, 0.6, 0.0, 9.0), 3000, seed=4)
    first = nn.query(q0)
    q1 = q0 + np.array([0.004, -0.003, 0.001])  # an ICP step later: the points moved a little
    hinted, plain, want = nn.query(q1, hint=first), nn.query(q1), brute.query(q1)
    for f in ("sq_dist_m2", "base", "index", "found"):
        assert np.array_equal(getattr(hinted, f), getattr(plain, f)), f
        assert np.array_equal(getattr(hinted, f), getattr(want, f)), f
    # counted, not timed: the walk that starts at the last neighbour computes fewer distances
    assert hinted.computations.sum() < plain.computations.sum()
    # wrong hints (another query's neighbours) cost, never mislead
    wrong = lidarnn.NNResult(
        first.sq_dist_m2,
        np.roll(first.base, 7, axis=0),
        np.roll(first.index, 7, axis=0),
        first.found,
        first.computations,
        0.0,
    )
    assert np.array_equal(nn.query(q1, hint=wrong).index, plain.index)
    # the other engines take the argument and ignore it
    assert np.array_equal(brute.query(q1, hint=first).index, want.index)
    with pytest.raises(ValueError, match="hint is for"):
        nn.query(q1[:10], hint=first)


def test_a_chain_of_hinted_queries_answers_from_the_carry_and_equals_the_oracle(frames):
    bases, poses = frames[:3], [pose(), pose(1.0, 0.2, 0.0, 3.0), pose(2.0, 0.4, 0.0, 6.0)]
    nn = lidarnn.NearestNeighbors(bases, poses, engine="exact", carry_margin_m=0.05)
    brute = lidarnn.NearestNeighbors(bases, poses, engine="brute")
    q = queries(frames[3], pose(2.9, 0.6, 0.0, 9.0), 3000, seed=5)
    assert lidarnn.NearestNeighbors(bases, poses).query(q, hint=nn.query(q)).carry is None  # off
    rng = np.random.default_rng(6)
    r = nn.query(q)
    assert r.carry is None  # a plain query keeps nothing
    reused = []
    for step in (0.01, 0.004, 0.002, 0.001, 0.5, 0.003, 0.001):  # ICP-like steps, one jump
        q = q + step * rng.normal(size=3) / np.sqrt(3)
        r = nn.query(q, hint=r)
        want = brute.query(q)
        for f in ("sq_dist_m2", "base", "index", "found"):
            assert np.array_equal(getattr(r, f), getattr(want, f)), (step, f)
        reused.append(r.carry.reused)
    # the first hinted query only notes where the points are; the next collects leaves within
    # 1.5 times the step just made, and the one after that is answered from them
    assert reused[:2] == [0, 0] and reused[2] > 0 and reused[3] > 0
    assert reused[4] < reused[3] / 10  # after the jump the walks begin again
    assert r.carry.walked + r.carry.reused > 0


def test_any_query_order_gets_the_same_answers_in_that_order(frames):
    """The exact engine walks an incoherent query set in an order of its own (a Morton curve):
    a whole frame in ring-major, firing (column by column) and shuffled order gets brute
    force's answers in the caller's order, on one and two threads, hinted and carried."""
    bases, poses = frames[:3], [pose(), pose(1.0, 0.2, 0.0, 3.0), pose(2.0, 0.4, 0.0, 6.0)]
    qf, T = frames[3], pose(2.9, 0.6, 0.0, 9.0)
    pts = qf.points().astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    rank = np.full(qf.valid.shape, -1)
    rank[qf.valid] = np.arange(len(pts))
    orders = {
        "ring-major": np.arange(len(pts)),
        "firing": rank.T[qf.valid.T],
        "shuffled": np.random.default_rng(4).permutation(len(pts)),
    }
    brute = lidarnn.NearestNeighbors(bases, poses, engine="brute", threads=2)
    want = brute.query(pts, k=2)
    steps = (0.003, 0.001)  # hinted, then answered from the carry
    want_moved = {step: brute.query(pts + step, k=2) for step in steps}
    for threads in (1, 2):
        nn = lidarnn.NearestNeighbors(bases, poses, threads=threads, carry_margin_m=0.05)
        for name, perm in orders.items():
            q = pts[perm]
            r = nn.query(q, k=2)
            for f in ("sq_dist_m2", "base", "index", "found"):
                assert np.array_equal(getattr(r, f), getattr(want, f)[perm]), (name, threads, f)
            for step in steps:
                r = nn.query(q + step, k=2, hint=r)
                ref = want_moved[step]
                for f in ("sq_dist_m2", "base", "index", "found"):
                    assert np.array_equal(getattr(r, f), getattr(ref, f)[perm]), (name, step, f)


@pytest.mark.parametrize("method", EXACT)
def test_threads_do_not_change_results(frames, method):
    q = queries(frames[5], pose(0.5, 0.5, 0, 5), 1000, seed=3)
    r1 = lidarnn.NearestNeighbors(frames[:2], engine=method, threads=1).query(q, k=2)
    r2 = lidarnn.NearestNeighbors(frames[:2], engine=method, threads=2).query(q, k=2)
    for f in ("sq_dist_m2", "base", "index", "found", "computations"):
        assert np.array_equal(getattr(r1, f), getattr(r2, f)), f


@pytest.mark.parametrize("method", EXACT)
def test_bad_queries_and_empty_bases(frames, method):
    f = frames[0]
    nn = lidarnn.NearestNeighbors([f], engine=method, max_distance_m=1.0)
    q = np.array([[np.nan, 0, 0], [np.inf, 1, 1], [1e6, 0, 0], [5.0, 0.0, -1.7]])
    r = nn.query(q)
    assert (
        not r.found[:3].any() and np.all(r.index[:3] == -1) and np.all(np.isinf(r.sq_dist_m2[:3]))
    )
    assert r.computations[0] == 0 and r.computations[1] == 0
    empty = lidarnn.Frame(
        xyz=np.full((16, 10, 3), np.nan, np.float32),
        valid=np.zeros((16, 10), bool),
        intensity=np.zeros((16, 10), np.uint8),
        stamp_ns=np.zeros((16, 10), np.int64),
    )
    r = lidarnn.NearestNeighbors([empty], engine=method).query(q)
    assert not r.found.any()
    r = nn.query(np.zeros((0, 3)))
    assert r.sq_dist_m2.shape == (0, 1)
    with pytest.raises(ValueError, match="k must be"):
        nn.query(q, k=0)
    with pytest.raises(ValueError, match="shape"):
        nn.query(np.zeros((4, 2)))


def test_bad_construction(frames):
    f = frames[0]
    with pytest.raises(ValueError, match="poses"):
        lidarnn.NearestNeighbors([f], [np.eye(4), np.eye(4)])
    with pytest.raises(ValueError, match="4 x 4"):
        lidarnn.NearestNeighbors([f], [np.eye(3)])
    with pytest.raises(ValueError, match="orthonormal"):
        lidarnn.NearestNeighbors([f], [np.diag([2.0, 1, 1, 1])])
    with pytest.raises(ValueError, match="unknown engine"):
        lidarnn.NearestNeighbors([f], engine="magic")
    with pytest.raises(ValueError, match="at least one"):
        lidarnn.NearestNeighbors([])
    with pytest.raises(ValueError, match="max_distance"):
        lidarnn.NearestNeighbors([f], engine="brute", max_distance_m=0).query(np.zeros((1, 3)))


@pytest.fixture(scope="module")
def frames20(tmp_path_factory):
    """20 Hz: 16 x 900 frames (the paper's 14,400-point frame)."""
    p = tmp_path_factory.mktemp("nn") / "seq20.pcap"
    simulate(p, frames=3, rpm=1200, seed=9, speed_mps=4.0)
    return list(lidarnn.open(p))[:3]


def test_paper_engine_full_walk_is_exact_and_nnt_trades_recall(frames20):
    bases, qf = frames20[:2], frames20[2]
    assert qf.shape == (16, 900)
    poses = [np.eye(4)] * 2
    T = pose(0.3, 0.0, 0.0, -1.0)
    ref = lidarnn.NearestNeighbors(bases, poses, engine="brute").query_frame(qf, T)
    full = lidarnn.NearestNeighbors(bases, poses, engine="paper", nnt_m=0.0).query_frame(qf, T)
    for f in ("sq_dist_m2", "base", "index", "found"):
        assert np.array_equal(getattr(full, f), getattr(ref, f)), f
    ok = ref.found[:, 0].astype(bool)
    recall, cost = [], []
    for la in (5, 50, 400):
        r = lidarnn.NearestNeighbors(
            bases, poses, engine="paper", nnt_m=0.3, lookahead=la
        ).query_frame(qf, T)
        recall.append(np.mean(r.sq_dist_m2[ok, 0] == ref.sq_dist_m2[ok, 0]))
        cost.append(r.computations[ok].mean())
    assert recall[0] <= recall[1] <= recall[2] and recall[0] < 1.0  # the paper's misses are real
    assert cost[1] < ref.computations[ok].mean()


def _same(a, b):
    return all(
        np.array_equal(getattr(a, f), getattr(b, f))
        for f in ("sq_dist_m2", "base", "index", "found")
    )


@pytest.mark.parametrize(
    "rel",
    [
        "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap",
        "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap",
    ],
)
def test_exact_equals_oracle_on_real_frames(rel):
    from conftest import real_file

    frames = [f for f in lidarnn.open(real_file(rel))]
    full = sorted(frames, key=lambda f: -f.num_valid)[:4]
    bases, qf = full[:3], full[3]
    poses = [np.eye(4), pose(0.5, 0, 0, 1.0), pose(-1.0, 0.5, 0.1, -10.0)]
    rng = np.random.default_rng(4)
    for T in (pose(0.5, 0.2, 0.0, 1.0), pose(2.0, -1.0, 0.05, 10.0)):
        for k, md in ((1, None), (5, 1.0)):
            q = qf.points().astype(np.float64) @ T[:3, :3].T + T[:3, 3]
            q = q[rng.choice(len(q), min(3000, len(q)), replace=False)]
            a = lidarnn.NearestNeighbors(bases, poses, engine="exact", max_distance_m=md).query(
                q, k
            )
            b = lidarnn.NearestNeighbors(bases, poses, engine="brute", max_distance_m=md).query(
                q, k
            )
            assert _same(a, b)
            assert a.computations.mean() < 0.2 * b.computations.mean()


def test_exact_with_dropped_packets_and_near_sensor_queries(frames):
    base = frames[0]
    holed = lidarnn.Frame(
        xyz=base.xyz.copy(),
        valid=base.valid.copy(),
        intensity=base.intensity,
        stamp_ns=base.stamp_ns,
    )
    holed.valid[:, 300:420] = False  # a run of lost packets
    holed.xyz[:, 300:420] = np.nan
    holed.valid[5, ::7] = False  # scattered missing returns
    rng = np.random.default_rng(6)
    near = rng.uniform(-0.8, 0.8, (500, 3))  # |q| below the max distance
    far = queries(frames[1], pose(3.0, 1.0, 0.2, 120.0), 1500, seed=7)
    q = np.vstack([near, far])
    for md in (None, 1.5):
        a = lidarnn.NearestNeighbors(
            [holed, frames[2]], [np.eye(4), pose(1, 0, 0, 30)], engine="exact", max_distance_m=md
        ).query(q, k=3)
        b = lidarnn.NearestNeighbors(
            [holed, frames[2]], [np.eye(4), pose(1, 0, 0, 30)], engine="brute", max_distance_m=md
        ).query(q, k=3)
        assert _same(a, b)


def test_renamed_options_still_work_with_a_warning(frames):
    """``method``, ``max_distance`` and ``nnt`` (and ``NNResult.sq_dist``) were renamed; the old
    names answer the same for one release, each with a DeprecationWarning naming the new one."""
    q = np.random.default_rng(7).uniform(-20, 20, (200, 3))
    new = lidarnn.NearestNeighbors(frames[:1], engine="paper", max_distance_m=2.0, nnt_m=0.2)
    with pytest.warns(DeprecationWarning, match="'engine'") as seen:
        old = lidarnn.NearestNeighbors(frames[:1], method="paper", max_distance=2.0, nnt=0.2)
    assert {str(w.message).split("use ")[1].split()[0] for w in seen} == {
        "'engine'",
        "'max_distance_m'",
        "'nnt_m'",
    }
    a, b = new.query(q), old.query(q)
    with pytest.warns(DeprecationWarning, match="sq_dist_m2"):
        assert np.array_equal(b.sq_dist, a.sq_dist_m2)
    with pytest.warns(DeprecationWarning, match="'engine'"):
        assert old.method == "paper"
    with pytest.raises(TypeError, match="same option"):
        lidarnn.NearestNeighbors(frames[:1], engine="brute", method="brute")
    with pytest.raises(TypeError, match="unexpected keyword"):
        lidarnn.NearestNeighbors(frames[:1], engin="brute")
