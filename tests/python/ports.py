"""Loopback ports for tests and benches that replay a capture over UDP (stdlib only)."""

import random
import socket


def free_port_offset(seed: int = 7, data_port: int = 6699, info_port: int = 7788) -> int:
    """A port offset at which both the data and the info port are free on 127.0.0.1, for
    replaying a capture over loopback (``_core.replay_udp(..., offset, ...)``); raises OSError
    when 50 tries find none."""
    rng = random.Random(seed)
    for _ in range(50):
        off = rng.randrange(20000, 40000)
        try:
            for port in (data_port + off, info_port + off):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind(("127.0.0.1", port))
            return off
        except OSError:
            continue
    raise OSError("no free pair of UDP ports on loopback")
