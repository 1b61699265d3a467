// Link-layer frames built by hand (independent of PcapWriter), for the parse_link and pcap
// reader tests.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace lidarnn_test {

using Bytes = std::vector<uint8_t>;

// ---- hand-built frames (independent of PcapWriter) ----

inline void append16(Bytes& b, uint16_t v) {
  b.push_back(static_cast<uint8_t>(v >> 8));
  b.push_back(static_cast<uint8_t>(v));
}
inline void append32(Bytes& b, uint32_t v) {
  append16(b, static_cast<uint16_t>(v >> 16));
  append16(b, static_cast<uint16_t>(v));
}
inline void append_le32(Bytes& b, uint32_t v) {
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<uint8_t>(v >> (8 * i)));
}
inline void append16_le(Bytes& b, uint16_t v) {
  b.push_back(static_cast<uint8_t>(v));
  b.push_back(static_cast<uint8_t>(v >> 8));
}
inline Bytes cat(Bytes a, const Bytes& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

inline constexpr uint32_t kSrcIp = 0xC0A801C9;  // 192.168.1.201
inline constexpr uint32_t kDstIp = 0xC0A80165;  // 192.168.1.101

struct Ipv4Spec {
  int ihl = 5;
  uint8_t protocol = 17;
  uint16_t flags_offset = 0x4000;  // DF
  int total_bytes = -1;            // -1: correct
  int udp_bytes = -1;              // -1: correct
  uint8_t version = 4;
};

// IPv4 (options are NOPs) + UDP 2368 -> 2369 + payload.
inline Bytes ipv4_udp(const Bytes& payload, const Ipv4Spec& s = {}) {
  const size_t header_bytes = static_cast<size_t>(s.ihl) * 4;
  const size_t total = header_bytes + 8 + payload.size();
  Bytes b;
  b.push_back(static_cast<uint8_t>((s.version << 4) | s.ihl));
  b.push_back(0);
  append16(b, static_cast<uint16_t>(s.total_bytes >= 0 ? s.total_bytes : total));
  append16(b, 0x1234);
  append16(b, s.flags_offset);
  b.push_back(64);
  b.push_back(s.protocol);
  append16(b, 0);  // checksum: parse_link does not check it
  append32(b, kSrcIp);
  append32(b, kDstIp);
  while (b.size() < header_bytes) b.push_back(0x01);  // NOP options
  append16(b, 2368);
  append16(b, 2369);
  append16(b, static_cast<uint16_t>(s.udp_bytes >= 0 ? s.udp_bytes : 8 + payload.size()));
  append16(b, 0);
  return cat(b, payload);
}

// Ethernet with the given tag EtherTypes (outermost first) before `ethertype`.
inline Bytes ethernet(const Bytes& l3, uint16_t ethertype = 0x0800,
                      const std::vector<uint16_t>& tags = {}) {
  Bytes b(12, 0xAB);
  for (uint16_t tag : tags) {
    append16(b, tag);
    append16(b, 0x0064);  // TCI: VLAN 100
  }
  append16(b, ethertype);
  return cat(b, l3);
}

inline Bytes sll(const Bytes& l3, uint16_t protocol = 0x0800) {
  Bytes b;
  append16(b, 0);  // packet type: to us
  append16(b, 1);  // ARPHRD_ETHER
  append16(b, 6);
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<uint8_t>(i));
  append16(b, protocol);
  return cat(b, l3);
}

inline Bytes sll2(const Bytes& l3, uint16_t protocol = 0x0800) {
  Bytes b;
  append16(b, protocol);
  append16(b, 0);  // reserved
  append32(b, 2);  // interface index
  append16(b, 1);  // ARPHRD_ETHER
  b.push_back(0);  // packet type
  b.push_back(6);  // address length
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<uint8_t>(i));
  return cat(b, l3);
}

inline Bytes payload_of(size_t n, uint8_t first = 0) {
  Bytes p(n);
  for (size_t i = 0; i < n; ++i) p[i] = static_cast<uint8_t>(first + i);
  return p;
}

}  // namespace lidarnn_test
