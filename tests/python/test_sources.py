"""Sources beside pcap: raw payload files, ROS 2 bags (rosbags) and live UDP over loopback.
Each must give the same frames as the pcap of the same packets."""

from __future__ import annotations

import inspect
import threading

import numpy as np
import pytest

import lidarnn
from ports import free_port_offset
from lidarnn import _core
from conftest import real_file
from test_bad_input import read_datagrams, same


@pytest.fixture(scope="module")
def sim_pcap(tmp_path_factory):
    from lidarnn.sim import simulate

    p = tmp_path_factory.mktemp("src") / "sim.pcap"
    simulate(p, frames=3, seed=21, difop_period_s=0.1, speed_mps=10.0)
    return p


def test_raw_payload_file_matches_pcap(sim_pcap, tmp_path):
    raw = tmp_path / "payloads.bin"
    raw.write_bytes(b"".join(d.payload for d in read_datagrams(sim_pcap)))
    a, b = list(lidarnn.open(raw)), list(lidarnn.open(sim_pcap))
    assert len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    # a cut last payload is counted, the rest kept (the frames it touched lose its firings)
    raw.write_bytes(raw.read_bytes()[:-100])
    s = lidarnn.open(raw)
    got = list(s)
    assert s.stats()["truncated_file"] == 1 and len(got) >= len(b) - 1
    assert all(same(x, y) for x, y in zip(got[: len(b) - 2], b))


def test_raw_payload_einride_reads_every_packet():
    p = real_file("velodyne-vlp16-einride/recording.bin")
    s = lidarnn.open(p)
    frames = list(s)
    assert s.stats()["packets"] == 1000 and "1206 bytes" in s.describe()
    # no capture clock: the sensor's time past the hour, rising, never negative
    stamps = [f.stamp for f in frames]
    assert all(0 <= t < 3600 * 10**9 for t in stamps) and stamps == sorted(stamps)


def test_unrecognised_file_is_a_clear_error(tmp_path):
    p = tmp_path / "junk.bin"
    p.write_bytes(bytes(range(256)) * 20)
    with pytest.raises(lidarnn.Error, match="junk.bin"):
        lidarnn.open(p)


def _write_robosense_bag(path, datagrams, per_message=76, mcap=False):
    """A ROS 2 bag of robosense_msgs/RobosenseScan, 76 packets per message (like nebula);
    sqlite3 storage, or MCAP (rosbags >= 0.11 writes it)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    from lidarnn.bag import _BUILTIN

    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name in ("RobosensePacket", "RobosenseScan"):
        types.update(
            get_types_from_msg(
                (_BUILTIN / "robosense_msgs" / f"{name}.msg").read_text(),
                f"robosense_msgs/msg/{name}",
            )
        )
    ts.register(types)
    Packet, Scan = (
        ts.types["robosense_msgs/msg/RobosensePacket"],
        ts.types["robosense_msgs/msg/RobosenseScan"],
    )
    Time, Header = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]

    def stamp(ns):
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    # rosbags >= 0.10.9 asks for the bag version (8: what Humble writes); older ones write 8
    kw = {"version": 8} if "version" in inspect.signature(Writer).parameters else {}
    if mcap:
        from rosbags.rosbag2 import StoragePlugin

        kw["storage_plugin"] = StoragePlugin.MCAP
    with Writer(path, **kw) as w:
        conn = w.add_connection("/robosense_packets", Scan.__msgtype__, typestore=ts)
        for i in range(0, len(datagrams), per_message):
            chunk = datagrams[i : i + per_message]
            pk = []
            for d in chunk:
                buf = np.zeros(1500, np.uint8)
                buf[: len(d.payload)] = np.frombuffer(d.payload, np.uint8)
                pk.append(
                    Packet(
                        stamp=stamp(d.stamp_ns),
                        is_difop=int(d.dst_port == 7788),
                        data=buf,
                        size=len(d.payload),
                    )
                )
            msg = Scan(header=Header(stamp=stamp(chunk[0].stamp_ns), frame_id="rs16"), packets=pk)
            w.write(conn, chunk[0].stamp_ns, ts.serialize_cdr(msg, Scan.__msgtype__))


def test_rs16_bag_matches_pcap(sim_pcap, tmp_path):
    bag = tmp_path / "rs16_bag"
    _write_robosense_bag(bag, read_datagrams(sim_pcap))
    a, b = list(lidarnn.open(bag)), list(lidarnn.open(sim_pcap))
    assert len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    db3 = next(bag.glob("*.db3"))
    assert len(list(lidarnn.open(db3))) == len(b)  # the .db3 file itself works too


def test_bag_without_definitions_is_clear(tmp_path, sim_pcap):
    bag = tmp_path / "b"
    _write_robosense_bag(bag, read_datagrams(sim_pcap)[:10])
    with pytest.raises(ValueError, match="no topic"):
        list(lidarnn.open(bag, topic="/nope"))


def test_real_bags_read_every_packet():
    for rel, n in [
        ("robosense-helios16p/rosbag2_2023_08_03-11_02_46_0.db3", 751),
        ("velodyne-vlp16-dual-nebula/1673400471837873222_0.db3", 603),
    ]:
        s = lidarnn.open(real_file(rel))
        list(s)
        assert s.stats()["packets"] == n


def _free_offset():
    try:
        return free_port_offset(7)
    except OSError as e:
        pytest.fail(str(e))


def _live(capture, rate, extra_senders=(), name_data_port=True, **opts):
    off = _free_offset()
    if name_data_port:
        opts["data_port"] = 6699 + off
    stream = lidarnn.open(
        f"udp://127.0.0.1:{6699 + off}", info_port=7788 + off, timeout_s=1.5, **opts
    )
    sent = {}

    def play():
        sent["n"], sent["s"] = _core.replay_udp(str(capture), "127.0.0.1", rate, off, "")

    threads = [threading.Thread(target=play)]
    for src in extra_senders:
        threads.append(
            threading.Thread(
                target=lambda src=src: _core.replay_udp(str(capture), "127.0.0.1", rate, off, src)
            )
        )
    for t in threads:
        t.start()
    frames = list(stream)
    for t in threads:
        t.join()
    return frames, stream.stats(), sent


@pytest.mark.parametrize("rate", [1.0, 10.0])
def test_live_udp_matches_file(sim_pcap, rate):
    frames, st, sent = _live(sim_pcap, rate)
    ref = list(lidarnn.open(sim_pcap))
    assert st["packets"] == sent["n"], "packets lost on loopback"
    assert st["udp_queue_overflow"] == 0 and st["udp_kernel_drops"] == 0
    assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))
    if rate == 1.0:  # paced at the sensor's own rate: ~0.4 s for 3 revolutions
        assert sent["s"] >= 0.25


def test_live_udp_rejects_other_hosts(sim_pcap):
    frames, st, sent = _live(
        sim_pcap, 10.0, extra_senders=("127.0.0.2",), sensor_address="127.0.0.1"
    )
    ref = list(lidarnn.open(sim_pcap))
    assert st["udp_rejected_source"] == sent["n"]  # every packet of the second host
    assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))


def test_live_udp_uri_port_is_the_data_port(sim_pcap):
    # 6699 + offset is no sensor's default port: the URI names it, no data_port needed
    frames, st, sent = _live(sim_pcap, 10.0, name_data_port=False)
    ref = list(lidarnn.open(sim_pcap))
    assert st["foreign"] == 0 and st["packets"] == sent["n"]
    assert len(frames) == len(ref) and all(same(a, b) for a, b in zip(frames, ref))


def test_live_udp_sensor_address_any_is_an_error():
    port = 7000 + free_port_offset(8, 7000, 7001)
    with pytest.raises(lidarnn.Error, match=r"sensor_address 0\.0\.0\.0 is the 'any' address"):
        lidarnn.open(f"udp://127.0.0.1:{port}", sensor_address="0.0.0.0")


def _send_when_bound(port, datagrams, source="127.0.0.1"):
    """Waits until a socket is bound to UDP `port` (Linux's /proc/net/udp lists it: a probe
    bind would hold the port itself for a moment), then sends."""
    import socket
    import time

    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        with open("/proc/net/udp") as f:
            local = [line.split()[1] for line in f.readlines()[1:]]
        if any(a.endswith(f":{port:04X}") for a in local):
            break
        time.sleep(0.01)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((source, 0))
        for d in datagrams:
            s.sendto(d, ("127.0.0.1", port))


@pytest.mark.parametrize("case", ["junk", "other_host", "nothing"])
def test_cli_live_run_that_decodes_nothing_exits_2(case, capsys):
    from lidarnn.cli import main

    port = 7000 + free_port_offset(9, 7000, 7001)
    rng = np.random.default_rng(3)
    junk = [rng.integers(0, 256, 300, dtype=np.uint8).tobytes() for _ in range(30)]
    args = ["info", f"udp://127.0.0.1:{port}", "--timeout-s", "0.5"]
    if case == "other_host":
        args += ["--sensor-address", "127.0.0.3"]
    t = threading.Thread(target=_send_when_bound, args=(port, [] if case == "nothing" else junk))
    t.start()
    rc = main(args)
    t.join()
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(f"lidarnn info: error: live UDP udp://127.0.0.1:{port} (port {port})")
    arrived = f"30 UDP datagrams on port {port} from 127.0.0.1, 0 decoded: "
    assert err.endswith(
        {
            "junk": arrived + "30 not a known sensor's packets on the data port",
            "other_host": arrived + "30 not from --sensor-address 127.0.0.3",
            "nothing": "no UDP datagram arrived in 0.5 s",
        }[case]
    ), err


def test_live_udp_bad_uri():
    with pytest.raises(lidarnn.Error, match="udp://"):
        lidarnn.open("udp://nohost")
    with pytest.raises(lidarnn.Error, match="bad port"):
        lidarnn.open("udp://127.0.0.1:99999")


@pytest.mark.parametrize(
    "rel",
    [
        "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap",
        "robosense-helios16p/rosbag2_2023_08_03-11_02_46_0.db3",
        "velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap",
        "velodyne-hdl32e-veloview/monterey-first-100-packets.pcap",
        "velodyne-vlp16-dual-nebula/1673400471837873222_0.db3",
        "velodyne-vlp32c-nebula/1713492677464078412_0.db3",
        "velodyne-vlp16-einride/recording.bin",
        "velodyne-vlp16-lidar-utils/velodyne_vlp16.pcap",
    ],
)
def test_info_json_on_every_source(rel):
    import json
    import subprocess
    import sys

    p = real_file(rel)
    r = subprocess.run(
        [sys.executable, "-m", "lidarnn", "info", str(p), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for k in ("sensor", "packets", "frames", "points", "malformed", "dropped"):
        assert k in d
    assert d["sensor"] and d["frames"] >= 1 and d["points"] > 0


def test_bag_and_pcap_of_the_same_capture_are_identical():
    for bag, pcap in [
        (
            "robosense-helios16p/rosbag2_2023_08_03-11_02_46_0.db3",
            "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap",
        ),
        (
            "velodyne-vlp16-dual-nebula/1673400471837873222_0.db3",
            "velodyne-vlp16-dual-nebula/vlp16_dual_4frames_DERIVED_from_rosbag.pcap",
        ),
        (
            "velodyne-vlp32c-nebula/1713492677464078412_0.db3",
            "velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap",
        ),
    ]:
        a = list(lidarnn.open(real_file(bag)))
        b = list(lidarnn.open(real_file(pcap)))
        assert len(a) == len(b) > 0
        for x, y in zip(a, b):
            assert same(x, y)
            assert (x.second is None) == (y.second is None)
            if x.second is not None:
                assert same(x.second, y.second)


@pytest.mark.parametrize(
    "rel,split_deg,sensor,complete",
    [
        # captures cut by another driver (nebula bags) split where its scans begin
        ("velodyne-vlp16-veloview/vlp-16-test-90deg-1-50-frames.pcap", 0.0, "vlp16", 50),
        ("velodyne-hdl32e-veloview/monterey-first-100-packets.pcap", 0.0, "hdl32e", 17),
        ("velodyne-vlp16-einride/recording.bin", 0.0, "vlp16", 12),
        ("velodyne-vlp16-dual-nebula/vlp16_dual_4frames_DERIVED_from_rosbag.pcap", 0.6, "vlp16", 4),
        ("velodyne-vlp32c-nebula/vlp32c_5frames_DERIVED_from_rosbag.pcap", 270.2, "vlp32c", 5),
        ("robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap", 4.6, "helios5515", 5),
    ],
)
def test_complete_frames_per_capture(rel, split_deg, sensor, complete):
    d = lidarnn.info(real_file(rel), split_deg=split_deg)
    assert d["sensor"] == sensor and d["complete_frames"] == complete
    assert d["frames"] - d["complete_frames"] <= 2  # at most a partial first and last frame
