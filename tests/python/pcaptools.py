"""Craft pcap / pcapng captures for tests, stdlib only.

Independent of the C++ code on purpose: it is a second, separate reading of the file formats,
so tests can write good captures and deliberately broken ones (odd link types, cut records,
lying length fields) without going through lidarnn.
"""

import struct
from dataclasses import dataclass

LINKTYPE_NULL = 0
LINKTYPE_ETHERNET = 1
LINKTYPE_RAW = 101
LINKTYPE_LOOP = 108
LINKTYPE_LINUX_SLL = 113
LINKTYPE_IPV4 = 228
LINKTYPE_LINUX_SLL2 = 276

MAGIC_MICROSECONDS = 0xA1B2C3D4
MAGIC_NANOSECONDS = 0xA1B23C4D

ETHERTYPE_IPV4 = 0x0800
ETHERTYPE_VLAN = 0x8100


@dataclass
class Datagram:
    """One UDP datagram: stamp in nanoseconds since the epoch, IPv4 addresses as integers."""

    payload: bytes
    stamp_ns: int = 0
    src_port: int = 6699
    dst_port: int = 6699
    src_ip: int = 0xC0A801C8  # 192.168.1.200
    dst_ip: int = 0xC0A80166  # 192.168.1.102


def ipv4_checksum(header: bytes) -> int:
    """RFC 791 header checksum of `header` (its checksum field set to zero)."""
    total = sum(struct.unpack(f"!{len(header) // 2}H", header))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


def ipv4_udp(d: Datagram, ident: int = 0) -> bytes:
    """IPv4 (no options, DF, TTL 64, valid checksum) + UDP (checksum 0) + payload."""
    udp = struct.pack("!HHHH", d.src_port, d.dst_port, 8 + len(d.payload), 0) + d.payload
    header = struct.pack(
        "!BBHHHBBHII", 0x45, 0, 20 + len(udp), ident & 0xFFFF, 0x4000, 64, 17, 0, d.src_ip, d.dst_ip
    )
    header = header[:10] + struct.pack("!H", ipv4_checksum(header)) + header[12:]
    return header + udp


def link_frame(linktype: int, ip_packet: bytes, vlan_id=None) -> bytes:
    """Wrap an IPv4 packet in the link header of `linktype`; `vlan_id` adds an 802.1Q tag
    (Ethernet only)."""
    if vlan_id is not None and linktype != LINKTYPE_ETHERNET:
        raise ValueError("a VLAN tag needs LINKTYPE_ETHERNET")
    if linktype == LINKTYPE_ETHERNET:
        macs = b"\xff" * 6 + bytes.fromhex("001c23174acc")
        tag = b"" if vlan_id is None else struct.pack("!HH", ETHERTYPE_VLAN, vlan_id & 0x0FFF)
        return macs + tag + struct.pack("!H", ETHERTYPE_IPV4) + ip_packet
    if linktype == LINKTYPE_LINUX_SLL:
        # packet type (0 = to us), ARPHRD_ETHER, address length, address (8 bytes), protocol
        return struct.pack("!HHH8sH", 0, 1, 6, bytes(8), ETHERTYPE_IPV4) + ip_packet
    if linktype == LINKTYPE_LINUX_SLL2:
        # protocol, reserved, interface index, ARPHRD_ETHER, packet type, address length, address
        return struct.pack("!HHIHBB8s", ETHERTYPE_IPV4, 0, 1, 1, 0, 6, bytes(8)) + ip_packet
    if linktype in (LINKTYPE_RAW, LINKTYPE_IPV4):
        return ip_packet
    raise ValueError(f"no frame builder for link type {linktype}")


def write_pcap_frames(
    path, frames, linktype: int, nanoseconds: bool = True, snaplen: int = 65535
) -> None:
    """Write a little-endian classic pcap of raw frames.

    `frames` holds (stamp_ns, frame_bytes) or (stamp_ns, frame_bytes, wire_len) tuples; a
    wire_len larger than the frame makes a snaplen-cut record. With nanoseconds=False the
    stamps are rounded down to microseconds (magic 0xA1B2C3D4).
    """
    magic = MAGIC_NANOSECONDS if nanoseconds else MAGIC_MICROSECONDS
    sub_per_second = 1_000_000_000 if nanoseconds else 1_000_000
    with open(path, "wb") as f:
        f.write(struct.pack("<IHHiIII", magic, 2, 4, 0, 0, snaplen, linktype))
        for frame in frames:
            stamp_ns, data = frame[0], frame[1]
            wire_len = frame[2] if len(frame) > 2 else len(data)
            sub = stamp_ns * sub_per_second // 1_000_000_000
            f.write(
                struct.pack(
                    "<IIII", sub // sub_per_second, sub % sub_per_second, len(data), wire_len
                )
            )
            f.write(data)


def write_pcap(
    path, datagrams, linktype: int = LINKTYPE_ETHERNET, nanoseconds: bool = True, vlan_id=None
) -> None:
    """Write `datagrams` (Datagram objects) as a classic pcap of `linktype`
    (ETHERNET with optional VLAN tag, LINUX_SLL, LINUX_SLL2, RAW or IPV4)."""
    frames = [
        (d.stamp_ns, link_frame(linktype, ipv4_udp(d, i), vlan_id)) for i, d in enumerate(datagrams)
    ]
    write_pcap_frames(path, frames, linktype, nanoseconds)


def _block(block_type: int, body: bytes) -> bytes:
    """One pcapng block: type, total length, body padded to 4 bytes, total length again."""
    body += bytes(-len(body) % 4)
    total = 12 + len(body)
    return struct.pack("<II", block_type, total) + body + struct.pack("<I", total)


def write_pcapng(path, datagrams, linktype: int = LINKTYPE_ETHERNET, vlan_id=None) -> None:
    """Write a minimal little-endian pcapng: Section Header Block, one Interface Description
    Block with if_tsresol = 9 (nanoseconds), then one Enhanced Packet Block per datagram."""
    shb = struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1)  # byte-order magic, v1.0, length unknown
    # linktype, reserved, snaplen; option if_tsresol (code 9, length 1, value 9); opt_endofopt
    idb = struct.pack("<HHI", linktype, 0, 65535) + struct.pack("<HHB3x", 9, 1, 9) + bytes(4)
    blocks = [_block(0x0A0D0D0A, shb), _block(1, idb)]
    for i, d in enumerate(datagrams):
        frame = link_frame(linktype, ipv4_udp(d, i), vlan_id)
        epb = (
            struct.pack(
                "<IIIII", 0, d.stamp_ns >> 32, d.stamp_ns & 0xFFFFFFFF, len(frame), len(frame)
            )
            + frame
        )
        blocks.append(_block(6, epb))
    with open(path, "wb") as f:
        f.write(b"".join(blocks))


def write_pcapng_interfaces(path, interfaces, packets) -> None:
    """A little-endian pcapng of several interfaces, as a capture on two NICs (or mergecap)
    writes it: `interfaces` holds (linktype, snaplen, tsresol) per Interface Description Block
    (tsresol = n: 10^-n s), all written up front; `packets` holds (interface, Datagram)."""
    shb = struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1)
    blocks = [_block(0x0A0D0D0A, shb)]
    for linktype, snaplen, tsresol in interfaces:
        blocks.append(
            _block(
                1,
                struct.pack("<HHI", linktype, 0, snaplen)
                + struct.pack("<HHB3x", 9, 1, tsresol)
                + bytes(4),
            )
        )
    for i, (iface, d) in enumerate(packets):
        frame = link_frame(interfaces[iface][0], ipv4_udp(d, i))
        ts = d.stamp_ns // 10 ** (9 - interfaces[iface][2])
        blocks.append(
            _block(
                6,
                struct.pack("<IIIII", iface, ts >> 32, ts & 0xFFFFFFFF, len(frame), len(frame))
                + frame,
            )
        )
    with open(path, "wb") as f:
        f.write(b"".join(blocks))


def read_pcap_datagrams(path) -> list[Datagram]:
    """The UDP datagrams of a little-endian classic Ethernet pcap (IPv4, no VLAN), in order:
    what a test needs to rewrite a real capture (drop, reorder, cut or add packets)."""
    with open(path, "rb") as f:
        data = f.read()
    magic, linktype = struct.unpack_from("<I", data)[0], struct.unpack_from("<I", data, 20)[0]
    if magic not in (MAGIC_MICROSECONDS, MAGIC_NANOSECONDS) or linktype != LINKTYPE_ETHERNET:
        raise ValueError(f"{path}: not a little-endian Ethernet pcap")
    ns_per_sub = 1 if magic == MAGIC_NANOSECONDS else 1000
    out, off = [], 24
    while off + 16 <= len(data):
        sec, sub, incl, _ = struct.unpack_from("<IIII", data, off)
        frame = data[off + 16 : off + 16 + incl]
        off += 16 + incl
        if struct.unpack_from(">H", frame, 12)[0] != ETHERTYPE_IPV4 or frame[23] != 17:
            continue
        ihl = (frame[14] & 0x0F) * 4
        src_ip, dst_ip = struct.unpack_from(">II", frame, 26)
        sport, dport, ulen = struct.unpack_from(">HHH", frame, 14 + ihl)
        payload = frame[14 + ihl + 8 : 14 + ihl + ulen]
        stamp = sec * 1_000_000_000 + sub * ns_per_sub
        out.append(Datagram(payload, stamp, sport, dport, src_ip, dst_ip))
    return out
