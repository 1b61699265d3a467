// PcapWriter: Ethernet/IPv4/UDP records through libpcap's dump API, nanosecond pcap.
#include <pcap/pcap.h>

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/source/source.hpp"

namespace lidarnn {
namespace {

constexpr int kSnaplenBytes = 65535;
constexpr size_t kEthernetBytes = 14, kIpv4Bytes = 20, kUdpBytes = 8;
constexpr size_t kHeadersBytes = kEthernetBytes + kIpv4Bytes + kUdpBytes;
constexpr int64_t kNsPerSecond = 1'000'000'000;
// Classic pcap stores seconds in 32 bits; older libpcaps treat them as signed.
constexpr int64_t kMaxStampNs =
    int64_t{std::numeric_limits<int32_t>::max()} * kNsPerSecond + (kNsPerSecond - 1);

constexpr uint8_t kDstMac[6] = {0xff, 0xff, 0xff, 0xff, 0xff, 0xff};  // broadcast, as sensors send
constexpr uint8_t kSrcMac[6] = {0x00, 0x1c, 0x23, 0x17, 0x4a, 0xcc};

void put16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v >> 8);
  p[1] = static_cast<uint8_t>(v);
}
void put32(uint8_t* p, uint32_t v) {
  put16(p, static_cast<uint16_t>(v >> 16));
  put16(p + 2, static_cast<uint16_t>(v));
}

// RFC 791 header checksum: one's-complement of the one's-complement sum of 16-bit words.
uint16_t ipv4_checksum(const uint8_t* header, size_t bytes) {
  uint32_t sum = 0;
  for (size_t i = 0; i + 1 < bytes; i += 2)
    sum += static_cast<uint32_t>((header[i] << 8) | header[i + 1]);
  while (sum >> 16) sum = (sum & 0xFFFFu) + (sum >> 16);
  return static_cast<uint16_t>(~sum);
}

}  // namespace

PcapWriter::PcapWriter(const std::string& path) : path_(path) {
  pcap_t* pcap =
      pcap_open_dead_with_tstamp_precision(DLT_EN10MB, kSnaplenBytes, PCAP_TSTAMP_PRECISION_NANO);
  if (pcap == nullptr) throw Error("cannot write capture '" + path + "': pcap_open_dead failed");
  pcap_dumper_t* dumper = pcap_dump_open(pcap, path.c_str());
  if (dumper == nullptr) {
    const std::string why = pcap_geterr(pcap);
    pcap_close(pcap);
    throw Error("cannot write capture '" + path + "': " + why);
  }
  pcap_ = pcap;
  dumper_ = dumper;
}

PcapWriter::~PcapWriter() {
  try {
    close();
  } catch (const Error&) {
    // A destructor must not throw; callers who care about flush errors call close() themselves.
  }
}

void PcapWriter::write(const PcapRecord& rec) {
  if (dumper_ == nullptr) throw Error(path_ + ": write after close");
  if (rec.payload.size() > kSnaplenBytes - kHeadersBytes)
    throw Error(path_ + ": UDP payload of " + std::to_string(rec.payload.size()) +
                " bytes does not fit a " + std::to_string(kSnaplenBytes) + "-byte record");
  if (rec.stamp_ns < 0 || rec.stamp_ns > kMaxStampNs)
    throw Error(path_ + ": stamp_ns " + std::to_string(rec.stamp_ns) +
                " outside the classic pcap range (1970..2038)");

  std::vector<uint8_t> frame(kHeadersBytes + rec.payload.size());
  uint8_t* eth = frame.data();
  std::memcpy(eth, kDstMac, 6);
  std::memcpy(eth + 6, kSrcMac, 6);
  put16(eth + 12, 0x0800);

  uint8_t* ip = eth + kEthernetBytes;
  ip[0] = 0x45;  // version 4, IHL 5
  ip[1] = 0;     // DSCP/ECN
  put16(ip + 2, static_cast<uint16_t>(kIpv4Bytes + kUdpBytes + rec.payload.size()));
  put16(ip + 4, static_cast<uint16_t>(records_));  // identification: record counter, wraps
  put16(ip + 6, 0x4000);                           // DF, offset 0
  ip[8] = 64;                                      // TTL
  ip[9] = 17;                                      // UDP
  put16(ip + 10, 0);
  put32(ip + 12, rec.src_ip);
  put32(ip + 16, rec.dst_ip);
  put16(ip + 10, ipv4_checksum(ip, kIpv4Bytes));

  uint8_t* udp = ip + kIpv4Bytes;
  put16(udp, rec.src_port);
  put16(udp + 2, rec.dst_port);
  put16(udp + 4, static_cast<uint16_t>(kUdpBytes + rec.payload.size()));
  put16(udp + 6, 0);  // checksum 0 = not computed, valid for IPv4
  if (!rec.payload.empty()) std::memcpy(udp + kUdpBytes, rec.payload.data(), rec.payload.size());

  pcap_pkthdr header{};
  // With nanosecond precision libpcap takes tv_usec as nanoseconds.
  header.ts.tv_sec = static_cast<time_t>(rec.stamp_ns / kNsPerSecond);
  header.ts.tv_usec = static_cast<suseconds_t>(rec.stamp_ns % kNsPerSecond);
  header.caplen = header.len = static_cast<bpf_u_int32>(frame.size());
  auto* dumper = static_cast<pcap_dumper_t*>(dumper_);
  pcap_dump(reinterpret_cast<u_char*>(dumper), &header, frame.data());
  if (std::ferror(pcap_dump_file(dumper)) != 0)
    throw Error(path_ + ": write failed after " + std::to_string(records_) + " records");
  ++records_;
}

void PcapWriter::close() {
  if (dumper_ == nullptr) return;
  auto* dumper = static_cast<pcap_dumper_t*>(dumper_);
  const bool flushed = pcap_dump_flush(dumper) == 0 && std::ferror(pcap_dump_file(dumper)) == 0;
  pcap_dump_close(dumper);
  pcap_close(static_cast<pcap_t*>(pcap_));
  dumper_ = pcap_ = nullptr;
  if (!flushed) throw Error(path_ + ": flushing the capture failed");
}

}  // namespace lidarnn
