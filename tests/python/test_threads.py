"""One object shared by several Python threads (issue 20, item 1): NN engines answer concurrent
queries in parallel with the answers of one thread; objects with state (Odometry, a stream) serialise
or refuse concurrent use with lidarnn.Error, never corrupt memory. `make tsan-python` runs this file
over a ThreadSanitizer build of the module."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import lidarnn
from lidarnn.sim import simulate

METHODS = ["exact", "paper", "kdtree", "brute"]


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    p = tmp_path_factory.mktemp("threads") / "drive.pcap"
    simulate(p, frames=5, seed=21, speed_mps=6.0, yaw_rate_dps=10.0)
    return p


@pytest.fixture(scope="module")
def frames(capture):
    return list(lidarnn.open(capture))


def run_threads(*targets):
    """Runs each target in its own thread; re-raises the first exception any of them raised."""
    errors = []

    def wrap(f):
        def run():
            try:
                f()
            except BaseException as e:  # noqa: BLE001 - reported to the test below
                errors.append(e)

        return run

    ts = [threading.Thread(target=wrap(f)) for f in targets]
    [t.start() for t in ts]
    [t.join() for t in ts]
    if errors:
        raise errors[0]


def same(a, b):
    for name in ("sq_dist_m2", "base", "index", "found"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("method", METHODS)
def test_concurrent_queries_with_different_k(frames, method):
    """The issue's script: one thread at k=1 over many points, one at k=8 over a few. Before
    per-call options, the second thread's k reached the first one's query (free(): invalid size)."""
    nn = lidarnn.NearestNeighbors(frames[:2], engine=method, nnt_m=0.2)
    f = frames[2]
    q = f.xyz[f.valid].astype(np.float64)
    q = q[:: (4 if method == "brute" else 1)]
    ref1, ref8 = nn.query(q, k=1), nn.query(q[:64], k=8)
    big = []
    done = threading.Event()

    def wide():
        for _ in range(6):
            big.append(nn.query(q, k=1))
        done.set()

    def narrow():
        n = 0
        while not done.is_set() or n < 20:
            same(nn.query(q[:64], k=8), ref8)
            n += 1

    run_threads(wide, narrow)
    for r in big:
        same(r, ref1)


def test_an_invalid_k_in_one_thread_leaves_the_other_alone(frames):
    nn = lidarnn.NearestNeighbors(frames[:2], engine="exact")
    q = frames[2].xyz[frames[2].valid].astype(np.float64)
    ref = nn.query(q, k=1)
    out, refused = [], []
    done = threading.Event()

    def good():
        for _ in range(5):
            out.append(nn.query(q, k=1))
        done.set()

    def bad():
        while not done.is_set():
            with pytest.raises(lidarnn.Error, match="k must be in 1..64"):
                nn.query(q[:16], k=1000)
            refused.append(1)

    run_threads(good, bad)
    assert refused
    for r in out:
        same(r, ref)


@pytest.mark.parametrize("bad", [0, 65, 2**31, -1, 1.5, "3", True])
def test_out_of_range_k_is_a_clear_error(frames, bad):
    nn = lidarnn.NearestNeighbors(frames[:1], engine="kdtree")
    with pytest.raises(lidarnn.Error):
        nn.query(np.zeros((3, 3)), k=bad)


def test_hinted_queries_in_threads_each_with_its_own_carry(frames):
    nn = lidarnn.NearestNeighbors(
        frames[:2], engine="exact", max_distance_m=1.0, carry_margin_m=0.05
    )
    q = frames[2].xyz[frames[2].valid][::7].astype(np.float64)
    ref = nn.query(q)

    def icp_like(seed):
        def run():
            rng = np.random.default_rng(seed)
            r = nn.query(q)
            for _ in range(15):
                moved = q + rng.normal(0, 0.005, q.shape)
                r = nn.query(moved, hint=r)
                same(r, nn.query(moved))
            same(nn.query(q, hint=r), ref)

        return run

    run_threads(icp_like(1), icp_like(2), icp_like(3))


def test_one_carry_shared_by_two_threads_is_refused(frames):
    nn = lidarnn.NearestNeighbors(frames[:2], engine="exact", carry_margin_m=0.05)
    q = np.repeat(frames[2].xyz[frames[2].valid].astype(np.float64), 3, axis=0)
    hint = nn.query(q, hint=nn.query(q))  # a result that carries
    assert hint.carry is not None
    refused = []
    stop = time.monotonic() + 20

    def user():
        while not refused and time.monotonic() < stop:
            try:
                nn.query(q, hint=hint)
            except lidarnn.Error as e:
                assert "carry is in use" in str(e)
                refused.append(e)

    run_threads(user, user)
    assert refused, "two threads using one carry for 20 s never overlapped"


def test_odometry_refuses_a_second_thread(frames):
    """Two threads registering frames into one Odometry segfaulted in transform_points; the order
    of frames is the trajectory, so a concurrent register is refused with lidarnn.Error."""
    odom = lidarnn.Odometry()
    odom.register(frames[0])
    refused, registered = [], []
    stop = time.monotonic() + 30

    def worker():
        while not refused and time.monotonic() < stop:
            for f in frames[1:]:
                try:
                    registered.append(odom.register(f))
                except lidarnn.Error as e:
                    assert "already running in another thread" in str(e)
                    refused.append(e)
                odom.cache_stats()  # safe to read meanwhile

    run_threads(worker, worker)
    assert refused, "two threads registering for 30 s never overlapped"
    assert all(np.isfinite(T).all() for T in registered)


def test_odometry_from_a_thread_pool_in_turn_gives_the_single_thread_trajectory(frames):
    one = lidarnn.Odometry()
    ref = [one.register(f) for f in frames]
    odom = lidarnn.Odometry()
    lock = threading.Lock()
    got = []

    def worker(part):
        def run():
            for f in part:
                with lock:
                    got.append((f.index, odom.register(f)))

        return run

    # in turn: frame i only after frame i - 1 (one thread per frame, each waiting for its turn)
    turns = [threading.Event() for _ in frames] + [threading.Event()]
    turns[0].set()

    def nth(i):
        def run():
            turns[i].wait()
            worker([frames[i]])()
            turns[i + 1].set()

        return run

    run_threads(*[nth(i) for i in range(len(frames))])
    got.sort(key=lambda p: p[0])
    for (_, T), R in zip(got, ref):
        np.testing.assert_array_equal(T, R)


def test_a_stream_shared_by_threads_hands_each_frame_to_one_of_them(capture):
    ref = [f.index for f in lidarnn.open(capture)]
    s = lidarnn.open(capture)
    seen = []
    lock = threading.Lock()

    def reader():
        for f in s:
            with lock:
                seen.append(f.index)
            s.stats()
            assert s.sensor == "rs16"

    run_threads(reader, reader, reader)
    assert sorted(seen) == sorted(ref)
    assert s.stats()["frames"] == len(ref)


def test_a_bag_stream_shared_by_threads():
    """A bag's messages are pulled from Python inside the reader (the GIL re-taken under the
    reader's lock): threads waiting for the lock must not hold the GIL (else: a deadlock)."""
    from conftest import real_file

    bag = real_file("velodyne-vlp16-dual-nebula")
    ref = [f.index for f in lidarnn.open(bag)]
    s = lidarnn.open(bag)
    seen = []

    def reader():
        for f in s:
            seen.append(f.index)

    run_threads(reader, reader)
    assert ref and sorted(seen) == sorted(ref)
