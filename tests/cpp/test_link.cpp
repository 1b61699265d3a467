// parse_link on hand-built frames: every link type, tags, IPv4 options and damage.
#include <gtest/gtest.h>
#include <pcap/pcap.h>

#include <cstdint>
#include <random>
#include <vector>

#include "link_util.hpp"
#include "lidarnn/source/source.hpp"

namespace lidarnn {
namespace {

using namespace lidarnn_test;

LinkResult parse(int dlt, const Bytes& frame, UdpView& out) {
  return parse_link(dlt, frame.data(), frame.size(), frame.size(), out);
}

void expect_udp(int dlt, const Bytes& frame, const Bytes& payload) {
  UdpView v;
  ASSERT_EQ(parse(dlt, frame, v), LinkResult::kUdp) << "dlt " << dlt;
  EXPECT_EQ(v.src_port, 2368);
  EXPECT_EQ(v.dst_port, 2369);
  EXPECT_EQ(v.src_ip, kSrcIp);
  EXPECT_EQ(v.dst_ip, kDstIp);
  ASSERT_EQ(v.size, payload.size());
  EXPECT_EQ(Bytes(v.payload, v.payload + v.size), payload);
}

TEST(Link, EthernetUdp) {
  const Bytes p = payload_of(100);
  expect_udp(DLT_EN10MB, ethernet(ipv4_udp(p)), p);
}

TEST(Link, EthernetPaddingIgnored) {
  const Bytes p = payload_of(3);
  expect_udp(DLT_EN10MB, cat(ethernet(ipv4_udp(p)), Bytes(15, 0)), p);
}

TEST(Link, EmptyUdpPayload) { expect_udp(DLT_EN10MB, ethernet(ipv4_udp({})), {}); }

TEST(Link, VlanAndQinQ) {
  const Bytes p = payload_of(40, 7);
  expect_udp(DLT_EN10MB, ethernet(ipv4_udp(p), 0x0800, {0x8100}), p);
  expect_udp(DLT_EN10MB, ethernet(ipv4_udp(p), 0x0800, {0x88A8, 0x8100}), p);
  expect_udp(DLT_EN10MB, ethernet(ipv4_udp(p), 0x0800, {0x9100, 0x8100}), p);
  expect_udp(DLT_EN10MB, ethernet(ipv4_udp(p), 0x0800, {0x88A8, 0x9100, 0x8100, 0x8100}), p);
}

TEST(Link, VlanTagCutShort) {
  Bytes frame(12, 0);
  append16(frame, 0x8100);
  append16(frame, 0x0064);  // TCI, then no inner EtherType
  UdpView v;
  EXPECT_EQ(parse(DLT_EN10MB, frame, v), LinkResult::kMalformed);
  EXPECT_EQ(parse_link(DLT_EN10MB, frame.data(), frame.size(), frame.size() + 30, v),
            LinkResult::kTruncated);
}

TEST(Link, LinuxSll) {
  const Bytes p = payload_of(33);
  expect_udp(DLT_LINUX_SLL, sll(ipv4_udp(p)), p);
  // libpcap re-inserts a VLAN tag after the SLL protocol field.
  Bytes tagged = sll({}, 0x8100);
  append16(tagged, 0x0064);
  append16(tagged, 0x0800);
  expect_udp(DLT_LINUX_SLL, cat(tagged, ipv4_udp(p)), p);
  UdpView v;
  EXPECT_EQ(parse(DLT_LINUX_SLL, sll(ipv4_udp(p), 0x86DD), v), LinkResult::kNotUdp);
}

TEST(Link, LinuxSll2) {
  const Bytes p = payload_of(21);
  expect_udp(DLT_LINUX_SLL2, sll2(ipv4_udp(p)), p);
  UdpView v;
  EXPECT_EQ(parse(DLT_LINUX_SLL2, sll2(ipv4_udp(p), 0x0806), v), LinkResult::kNotUdp);
  const Bytes header_only = sll2({});
  EXPECT_EQ(parse_link(DLT_LINUX_SLL2, header_only.data(), 19, 19, v), LinkResult::kMalformed);
}

TEST(Link, RawAndIpv4) {
  const Bytes p = payload_of(64);
  for (int dlt : {12, 101, 228}) expect_udp(dlt, ipv4_udp(p), p);
  Bytes ipv6(48, 0);
  ipv6[0] = 0x60;
  UdpView v;
  for (int dlt : {12, 101, 228}) EXPECT_EQ(parse(dlt, ipv6, v), LinkResult::kNotUdp);
  Ipv4Spec bad;
  bad.version = 5;
  EXPECT_EQ(parse(DLT_RAW, ipv4_udp(p, bad), v), LinkResult::kMalformed);
}

TEST(Link, NullBothByteOrders) {
  const Bytes p = payload_of(10);
  Bytes le, be;
  append_le32(le, 2);
  append32(be, 2);
  expect_udp(DLT_NULL, cat(le, ipv4_udp(p)), p);
  expect_udp(DLT_NULL, cat(be, ipv4_udp(p)), p);
  Bytes inet6;
  append_le32(inet6, 30);  // AF_INET6 on macOS
  UdpView v;
  EXPECT_EQ(parse(DLT_NULL, cat(inet6, ipv4_udp(p)), v), LinkResult::kNotUdp);
}

TEST(Link, LoopNetworkOrder) {
  const Bytes p = payload_of(10);
  Bytes be, le;
  append32(be, 2);
  append_le32(le, 2);
  expect_udp(DLT_LOOP, cat(be, ipv4_udp(p)), p);
  UdpView v;
  EXPECT_EQ(parse(DLT_LOOP, cat(le, ipv4_udp(p)), v), LinkResult::kNotUdp);
}

TEST(Link, Ipv4Options) {
  const Bytes p = payload_of(50, 3);
  for (int ihl = 6; ihl <= 15; ++ihl) {
    Ipv4Spec s;
    s.ihl = ihl;
    SCOPED_TRACE(ihl);
    expect_udp(DLT_EN10MB, ethernet(ipv4_udp(p, s)), p);
  }
}

TEST(Link, Ipv4BadHeader) {
  const Bytes p = payload_of(20);
  UdpView v;
  Ipv4Spec short_ihl;
  short_ihl.ihl = 4;
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, short_ihl)), v), LinkResult::kMalformed);
  Ipv4Spec short_total;
  short_total.total_bytes = 19;
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, short_total)), v), LinkResult::kMalformed);
  Ipv4Spec no_udp_room;
  no_udp_room.total_bytes = 24;  // 4 bytes after the header: no room for a UDP header
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, no_udp_room)), v), LinkResult::kMalformed);
  Ipv4Spec v6_in_v4;
  v6_in_v4.version = 6;  // EtherType says IPv4
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, v6_in_v4)), v), LinkResult::kMalformed);
}

TEST(Link, Fragment) {
  const Bytes p = payload_of(20);
  UdpView v;
  Ipv4Spec first;
  first.flags_offset = 0x2000;  // MF
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, first)), v), LinkResult::kFragment);
  Ipv4Spec later;
  later.flags_offset = 0x0010;  // offset 128 bytes, last fragment
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, later)), v), LinkResult::kFragment);
}

TEST(Link, NotUdp) {
  const Bytes p = payload_of(20);
  UdpView v;
  Ipv4Spec tcp;
  tcp.protocol = 6;
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, tcp)), v), LinkResult::kNotUdp);
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(Bytes(28, 0), 0x0806), v), LinkResult::kNotUdp);  // ARP
  Bytes ipv6(48, 0);
  ipv6[0] = 0x60;
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv6, 0x86DD), v), LinkResult::kNotUdp);
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv6, 0x86DD, {0x8100}), v), LinkResult::kNotUdp);
}

TEST(Link, UdpLengthOutOfRange) {
  const Bytes p = payload_of(20);
  UdpView v;
  Ipv4Spec too_large;
  too_large.udp_bytes = 8 + 21;
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, too_large)), v), LinkResult::kMalformed);
  Ipv4Spec too_small;
  too_small.udp_bytes = 7;
  EXPECT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, too_small)), v), LinkResult::kMalformed);
  Ipv4Spec shorter;  // shorter than the IP payload is fine: trailing bytes are not UDP payload
  shorter.udp_bytes = 8 + 5;
  UdpView ok;
  ASSERT_EQ(parse(DLT_EN10MB, ethernet(ipv4_udp(p, shorter)), ok), LinkResult::kUdp);
  EXPECT_EQ(ok.size, 5u);
}

TEST(Link, TruncatedRecord) {
  const Bytes frame = ethernet(ipv4_udp(payload_of(200)));
  UdpView v;
  // Cut inside the payload, inside the UDP header, inside the IP header, inside Ethernet.
  for (size_t caplen : {size_t{100}, size_t{40}, size_t{20}, size_t{10}}) {
    SCOPED_TRACE(caplen);
    EXPECT_EQ(parse_link(DLT_EN10MB, frame.data(), caplen, frame.size(), v),
              LinkResult::kTruncated);
  }
  // IP total length beyond even the wire length: the headers lie.
  EXPECT_EQ(parse_link(DLT_EN10MB, frame.data(), 100, 120, v), LinkResult::kMalformed);
  // A cut TCP packet is still "not UDP", not a truncation.
  Ipv4Spec tcp;
  tcp.protocol = 6;
  const Bytes tcp_frame = ethernet(ipv4_udp(payload_of(200), tcp));
  EXPECT_EQ(parse_link(DLT_EN10MB, tcp_frame.data(), 60, tcp_frame.size(), v), LinkResult::kNotUdp);
}

TEST(Link, UnknownDlt) {
  const Bytes frame = ethernet(ipv4_udp(payload_of(8)));
  UdpView v;
  EXPECT_EQ(parse(DLT_USER0, frame, v), LinkResult::kMalformed);
  EXPECT_EQ(parse(-1, frame, v), LinkResult::kMalformed);
}

TEST(Link, EveryPrefixStaysInBounds) {
  const std::vector<std::pair<int, Bytes>> frames = {
      {DLT_EN10MB, ethernet(ipv4_udp(payload_of(12)), 0x0800, {0x88A8, 0x8100})},
      {DLT_LINUX_SLL, sll(ipv4_udp(payload_of(12)))},
      {DLT_LINUX_SLL2, sll2(ipv4_udp(payload_of(12)))},
      {DLT_RAW, ipv4_udp(payload_of(12))},
      {DLT_LOOP, cat(Bytes{0, 0, 0, 2}, ipv4_udp(payload_of(12)))},
  };
  for (const auto& [dlt, frame] : frames) {
    for (size_t caplen = 0; caplen < frame.size(); ++caplen) {
      // An exact-size copy, so ASan sees any read past caplen.
      const Bytes cut(frame.begin(), frame.begin() + static_cast<std::ptrdiff_t>(caplen));
      UdpView v;
      EXPECT_EQ(parse_link(dlt, cut.data(), cut.size(), frame.size(), v), LinkResult::kTruncated)
          << "dlt " << dlt << " caplen " << caplen;
      EXPECT_EQ(parse_link(dlt, cut.data(), cut.size(), cut.size(), v), LinkResult::kMalformed)
          << "dlt " << dlt << " caplen " << caplen;
    }
  }
}

TEST(Link, RandomBytesStayInBounds) {
  std::mt19937 rng(20240611);
  std::uniform_int_distribution<int> byte(0, 255), length(0, 80);
  const Bytes valid = ipv4_udp(payload_of(16));
  for (int i = 0; i < 20000; ++i) {
    // Mutate a valid frame so the parser gets past its first checks often.
    Bytes frame = ethernet(valid, 0x0800, {0x8100});
    frame.resize(static_cast<size_t>(length(rng)));
    for (int k = 0; k < 3 && !frame.empty(); ++k)
      frame[static_cast<size_t>(byte(rng)) % frame.size()] = static_cast<uint8_t>(byte(rng));
    for (int dlt : {0, 1, 12, 101, 108, 113, 228, 276}) {
      UdpView v;
      if (parse_link(dlt, frame.data(), frame.size(), frame.size(), v) == LinkResult::kUdp) {
        ASSERT_GE(v.payload, frame.data());
        ASSERT_LE(v.payload + v.size, frame.data() + frame.size());
      }
    }
  }
}

}  // namespace
}  // namespace lidarnn

TEST(Link, Ipv4LengthBeyondFrameTrustsUdpLength) {
  // as in the VeloView VLP-16 capture: IPv4 total length 1234 in a 554-byte frame, UDP 520
  std::vector<uint8_t> f(14 + 20 + 520, 0);
  f[12] = 0x08;
  f[14] = 0x45;
  f[16] = 1234 >> 8;
  f[17] = 1234 & 0xFF;
  f[14 + 9] = 17;
  f[34 + 2] = 8308 >> 8;
  f[34 + 3] = 8308 & 0xFF;
  f[34 + 4] = 520 >> 8;
  f[34 + 5] = 520 & 0xFF;
  lidarnn::UdpView u;
  EXPECT_EQ(lidarnn::parse_link(1, f.data(), f.size(), f.size(), u), lidarnn::LinkResult::kUdp);
  EXPECT_TRUE(u.ip_length_mismatch);
  EXPECT_EQ(u.size, 512u);
  EXPECT_EQ(u.dst_port, 8308);
  f[34 + 4] = 0x09;  // UDP length beyond the frame too: malformed
  EXPECT_EQ(lidarnn::parse_link(1, f.data(), f.size(), f.size(), u),
            lidarnn::LinkResult::kMalformed);
}
