// parse_link: link-layer record -> UDP payload. Pure, no allocation, every read bounds-checked
// (it is fuzzed): multi-byte fields are assembled from bytes, never read through casts.
#include <cstddef>
#include <cstdint>

#include "lidarnn/source/source.hpp"

namespace lidarnn {
namespace {

// pcap link types (values as pcap_datalink returns them on Linux; 101 is LINKTYPE_RAW in files).
constexpr int kDltNull = 0;
constexpr int kDltEn10mb = 1;
constexpr int kDltRaw = 12;
constexpr int kLinktypeRaw = 101;
constexpr int kDltLoop = 108;
constexpr int kDltLinuxSll = 113;
constexpr int kDltIpv4 = 228;
constexpr int kDltLinuxSll2 = 276;

constexpr uint16_t kEtherIpv4 = 0x0800;
constexpr uint16_t kEtherVlan = 0x8100;
constexpr uint16_t kEtherQinQ = 0x88A8;
constexpr uint16_t kEtherQinQOld = 0x9100;  // pre-802.1ad QinQ outer tag

constexpr size_t kEthernetHeaderBytes = 14;
constexpr size_t kVlanTagBytes = 4;
constexpr size_t kSllHeaderBytes = 16;
constexpr size_t kSll2HeaderBytes = 20;
constexpr size_t kNullHeaderBytes = 4;
constexpr size_t kIpv4MinHeaderBytes = 20;
constexpr size_t kUdpHeaderBytes = 8;
constexpr uint8_t kIpProtoUdp = 17;
constexpr uint32_t kBsdFamilyInet = 2;  // AF_INET on every BSD and Linux

uint16_t be16(const uint8_t* p) { return static_cast<uint16_t>((p[0] << 8) | p[1]); }
uint32_t be32(const uint8_t* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | p[3];
}

// A field needing `need` bytes that are not all captured: the capture was cut short (snaplen)
// if the wire had them, otherwise the headers themselves are inconsistent.
LinkResult missing(size_t need, size_t wirelen) {
  return need <= wirelen ? LinkResult::kTruncated : LinkResult::kMalformed;
}

// IPv4 + UDP starting at data[off]. Header sanity and fragment/protocol come before the
// captured-length check, so a snaplen-cut TCP packet still counts as "not UDP".
LinkResult parse_ipv4(const uint8_t* data, size_t off, size_t caplen, size_t wirelen,
                      UdpView& out) {
  if (off + kIpv4MinHeaderBytes > caplen) return missing(off + kIpv4MinHeaderBytes, wirelen);
  const uint8_t* ip = data + off;
  if ((ip[0] >> 4) != 4) return LinkResult::kMalformed;
  const size_t header_bytes = size_t{ip[0] & 0x0Fu} * 4;
  if (header_bytes < kIpv4MinHeaderBytes) return LinkResult::kMalformed;
  if (off + header_bytes > caplen) return missing(off + header_bytes, wirelen);
  size_t total_bytes = be16(ip + 2);
  out.ip_length_mismatch = false;
  if (total_bytes < header_bytes) return LinkResult::kMalformed;
  if (off + total_bytes > wirelen) {
    // An IPv4 length beyond the frame, but a UDP length that fits what is there: real VLP-16
    // position packets do this (IP length 1234 in a 554-byte frame). Trust UDP, count it.
    const size_t have = caplen - off;
    if (ip[9] != kIpProtoUdp || (be16(ip + 6) & 0x3FFFu) != 0 ||
        have < header_bytes + kUdpHeaderBytes)
      return LinkResult::kMalformed;
    const size_t udp_len = be16(ip + header_bytes + 4);
    if (udp_len < kUdpHeaderBytes || header_bytes + udp_len > have) return LinkResult::kMalformed;
    total_bytes = header_bytes + udp_len;
    out.ip_length_mismatch = true;
  }

  const uint16_t flags_offset = be16(ip + 6);
  const bool more_fragments = (flags_offset & 0x2000u) != 0;
  const bool fragment_offset = (flags_offset & 0x1FFFu) != 0;
  if (more_fragments || fragment_offset) return LinkResult::kFragment;
  if (ip[9] != kIpProtoUdp) return LinkResult::kNotUdp;
  if (off + total_bytes > caplen) return LinkResult::kTruncated;  // <= wirelen, checked above

  const size_t ip_payload_bytes = total_bytes - header_bytes;
  if (ip_payload_bytes < kUdpHeaderBytes) return LinkResult::kMalformed;
  const uint8_t* udp = ip + header_bytes;
  const size_t udp_bytes = be16(udp + 4);
  if (udp_bytes < kUdpHeaderBytes || udp_bytes > ip_payload_bytes) return LinkResult::kMalformed;

  out.src_ip = be32(ip + 12);
  out.dst_ip = be32(ip + 16);
  out.src_port = be16(udp);
  out.dst_port = be16(udp + 2);
  out.payload = udp + kUdpHeaderBytes;
  out.size = udp_bytes - kUdpHeaderBytes;  // UDP length, not caplen: Ethernet padding excluded
  return LinkResult::kUdp;
}

// EtherType at data[type_off], possibly followed by 802.1Q / QinQ tags, then the L3 header.
LinkResult parse_ethertype(const uint8_t* data, size_t type_off, size_t caplen, size_t wirelen,
                           UdpView& out) {
  for (;;) {
    if (type_off + 2 > caplen) return missing(type_off + 2, wirelen);
    const uint16_t type = be16(data + type_off);
    if (type == kEtherVlan || type == kEtherQinQ || type == kEtherQinQOld) {
      type_off += kVlanTagBytes;  // TCI (2 bytes) + inner EtherType; the loop bounds-checks it
      continue;
    }
    if (type != kEtherIpv4) return LinkResult::kNotUdp;  // IPv6, ARP, 802.3 length, ...
    return parse_ipv4(data, type_off + 2, caplen, wirelen, out);
  }
}

// Raw IP: the version nibble tells IPv4 from IPv6.
LinkResult parse_raw(const uint8_t* data, size_t caplen, size_t wirelen, UdpView& out) {
  if (caplen < 1) return missing(1, wirelen);
  if ((data[0] >> 4) == 6) return LinkResult::kNotUdp;
  return parse_ipv4(data, 0, caplen, wirelen, out);
}

}  // namespace

LinkResult parse_link(int dlt, const uint8_t* data, size_t caplen, size_t wirelen, UdpView& out) {
  out = UdpView{};
  if (data == nullptr) caplen = 0;
  if (wirelen < caplen) wirelen = caplen;  // bytes we hold were on the wire, whatever it says
  switch (dlt) {
    case kDltEn10mb:
      if (caplen < kEthernetHeaderBytes) return missing(kEthernetHeaderBytes, wirelen);
      return parse_ethertype(data, 12, caplen, wirelen, out);
    case kDltLinuxSll:
      if (caplen < kSllHeaderBytes) return missing(kSllHeaderBytes, wirelen);
      // libpcap re-inserts VLAN tags after the SLL protocol field, as in Ethernet.
      return parse_ethertype(data, 14, caplen, wirelen, out);
    case kDltLinuxSll2:
      if (caplen < kSll2HeaderBytes) return missing(kSll2HeaderBytes, wirelen);
      if (be16(data) != kEtherIpv4) return LinkResult::kNotUdp;  // protocol leads in SLL2
      return parse_ipv4(data, kSll2HeaderBytes, caplen, wirelen, out);
    case kDltRaw:
    case kLinktypeRaw:
    case kDltIpv4:
      return parse_raw(data, caplen, wirelen, out);
    case kDltNull: {
      if (caplen < kNullHeaderBytes) return missing(kNullHeaderBytes, wirelen);
      // Family in the capturing host's byte order, which the file does not record: accept both.
      const uint32_t family_be = be32(data);
      const uint32_t family_le = (uint32_t{data[3]} << 24) | (uint32_t{data[2]} << 16) |
                                 (uint32_t{data[1]} << 8) | data[0];
      if (family_be != kBsdFamilyInet && family_le != kBsdFamilyInet) return LinkResult::kNotUdp;
      return parse_ipv4(data, kNullHeaderBytes, caplen, wirelen, out);
    }
    case kDltLoop:
      if (caplen < kNullHeaderBytes) return missing(kNullHeaderBytes, wirelen);
      if (be32(data) != kBsdFamilyInet) return LinkResult::kNotUdp;
      return parse_ipv4(data, kNullHeaderBytes, caplen, wirelen, out);
    default:
      return LinkResult::kMalformed;
  }
}

}  // namespace lidarnn
