// A packet source: pcap/pcapng files, raw payload files, live UDP and packets fed from outside
// (ROS 2 bags) are implementations of this one interface, each in its own file.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/sensors/packet.hpp"

namespace lidarnn {

/// Counters every source keeps (names as `lidarnn info --json` prints them).
struct SourceStats {
  int64_t records = 0;             ///< link-layer records / datagrams read
  int64_t udp_packets = 0;         ///< UDP datagrams handed on
  int64_t non_udp = 0;             ///< ARP, IPv6, TCP, ...: skipped, not an error
  int64_t malformed = 0;           ///< bad link/IP/UDP headers, lengths beyond the record
  int64_t fragments = 0;           ///< IPv4 fragments (sensors never fragment): skipped
  int64_t truncated_records = 0;   ///< records shorter on disk than on the wire (snaplen)
  int64_t ip_length_mismatch = 0;  ///< IPv4 total length beyond the frame (UDP length used)
  bool truncated_file = false;     ///< the file ended inside a record
  int64_t bytes_read = -1;         ///< of a file, how far it is read (-1: not a file): progress
  std::string truncation;          ///< where, when truncated_file
  /// Warnings of one kind of source, by their stats name (pcap: capture_resyncs,
  /// capture_skipped_bytes, pcapng_fallback, pcapng_bad_packets).
  std::map<std::string, int64_t> counters;
};

class PacketSource {
 public:
  virtual ~PacketSource() = default;
  /// Next UDP payload; false at the end. `out.data` stays valid until the next call.
  virtual bool next(Packet& out) = 0;
  virtual const SourceStats& stats() const = 0;
  virtual std::string describe() const = 0;  ///< e.g. "pcap file x.pcap, link type EN10MB"
};

struct PcapOptions {
  int user_layer_bytes = 0;  ///< bytes before the sensor payload inside the UDP payload
  int tail_layer_bytes = 0;  ///< bytes after it
};

/// The user-facing options of PcapOptions (see visit_options(DecoderOptions&)).
template <class V>
void visit_options(PcapOptions& p, V&& v) {
  v("user_layer_bytes", p.user_layer_bytes, "bytes before the sensor payload in each UDP payload");
  v("tail_layer_bytes", p.tail_layer_bytes, "bytes after it");
}

/// Opens a pcap or pcapng file through libpcap. Throws lidarnn::Error (what and where) if the
/// file is missing, is not a capture, or has a link type other than Ethernet (with 802.1Q / QinQ
/// tags), Linux cooked (SLL, SLL2), raw IPv4 or BSD loopback.
std::unique_ptr<PacketSource> open_pcap(const std::string& path, const PcapOptions& opt = {});

/// Link layer -> UDP payload, as a pure function (fuzzed and tested on its own).
enum class LinkResult { kUdp, kNotUdp, kMalformed, kFragment, kTruncated };
struct UdpView {
  const uint8_t* payload = nullptr;
  size_t size = 0;
  uint16_t src_port = 0, dst_port = 0;
  uint32_t src_ip = 0, dst_ip = 0;  ///< host byte order
  bool ip_length_mismatch = false;  ///< IPv4 length beyond the frame; the UDP length was used
};
/// `dlt` is the pcap link type (DLT_*), `caplen` the bytes present, `wirelen` the original length.
LinkResult parse_link(int dlt, const uint8_t* data, size_t caplen, size_t wirelen, UdpView& out);

/// One UDP datagram to write (simulator, tests, replay tools).
struct PcapRecord {
  int64_t stamp_ns = 0;
  uint32_t src_ip = 0xC0A801C8;  ///< 192.168.1.200
  uint32_t dst_ip = 0xC0A80166;  ///< 192.168.1.102
  uint16_t src_port = 6699, dst_port = 6699;
  std::vector<uint8_t> payload;
};

/// Writes Ethernet/IPv4/UDP records (valid IPv4 header checksum) through libpcap's dump API,
/// classic pcap with nanosecond stamps. Throws lidarnn::Error on I/O failure.
class PcapWriter {
 public:
  explicit PcapWriter(const std::string& path);
  ~PcapWriter();
  PcapWriter(const PcapWriter&) = delete;
  PcapWriter& operator=(const PcapWriter&) = delete;
  void write(const PcapRecord& rec);
  void close();
  int64_t records() const { return records_; }

 private:
  void* pcap_ = nullptr;    // pcap_t*
  void* dumper_ = nullptr;  // pcap_dumper_t*
  std::string path_;
  int64_t records_ = 0;
};

}  // namespace lidarnn
