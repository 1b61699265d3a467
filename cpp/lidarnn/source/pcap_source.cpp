// open_pcap: pcap / pcapng files through libpcap, UDP payloads out via parse_link.
#include <pcap/pcap.h>

#include <cstdint>
#include <memory>
#include <string>
#include <utility>

#include "lidarnn/error.hpp"
#include "lidarnn/source/source.hpp"

namespace lidarnn {
namespace {

constexpr int64_t kNsPerSecond = 1'000'000'000;

// Link types parse_link understands, as pcap_datalink reports them (LINKTYPE_RAW 101 in a file
// comes back as DLT_RAW 12).
bool supported_dlt(int dlt) {
  switch (dlt) {
    case DLT_EN10MB:
    case DLT_LINUX_SLL:
    case DLT_LINUX_SLL2:
    case DLT_RAW:
    case DLT_IPV4:
    case DLT_NULL:
    case DLT_LOOP:
      return true;
    default:
      return false;
  }
}

std::string dlt_name(int dlt) {
  const char* name = pcap_datalink_val_to_name(dlt);
  if (name != nullptr) return name;
  // libpcap's table has no names for the private-use range, the commonest "wrong export".
  if (dlt >= DLT_USER0 && dlt <= DLT_USER15) return "USER" + std::to_string(dlt - DLT_USER0);
  return "unknown";
}

class PcapSource final : public PacketSource {
 public:
  PcapSource(pcap_t* pcap, std::string path, const PcapOptions& opt)
      : pcap_(pcap), dlt_(pcap_datalink(pcap)), path_(std::move(path)), opt_(opt) {}
  ~PcapSource() override { pcap_close(pcap_); }
  PcapSource(const PcapSource&) = delete;
  PcapSource& operator=(const PcapSource&) = delete;

  bool next(Packet& out) override {
    while (!done_) {
      pcap_pkthdr* header = nullptr;
      const u_char* data = nullptr;
      const int rc = pcap_next_ex(pcap_, &header, &data);
      if (rc == PCAP_ERROR_BREAK) {  // clean end of file
        done_ = true;
        break;
      }
      if (rc == PCAP_ERROR) {  // short or corrupt record: keep what came before, never throw
        done_ = true;
        stats_.truncated_file = true;
        stats_.truncation = path_ + ": capture ends inside record " +
                            std::to_string(stats_.records + 1) + " (" + pcap_geterr(pcap_) + ")";
        break;
      }
      if (rc != 1) continue;  // 0 = live-capture timeout; offline files do not produce it
      if (deliver(*header, data, out)) return true;
    }
    return false;
  }

  const SourceStats& stats() const override { return stats_; }

  std::string describe() const override {
    return "pcap '" + path_ + "' (link type " + dlt_name(dlt_) + ")";
  }

 private:
  // Counts one record; true if it yields a UDP payload (filled into `out`).
  bool deliver(const pcap_pkthdr& header, const u_char* data, Packet& out) {
    ++stats_.records;
    if (header.caplen < header.len) ++stats_.truncated_records;
    UdpView udp;
    switch (parse_link(dlt_, data, header.caplen, header.len, udp)) {
      case LinkResult::kUdp:
        stats_.ip_length_mismatch += udp.ip_length_mismatch;
        break;
      case LinkResult::kNotUdp:
        ++stats_.non_udp;
        return false;
      case LinkResult::kFragment:
        ++stats_.fragments;
        return false;
      case LinkResult::kMalformed:
        ++stats_.malformed;
        return false;
      case LinkResult::kTruncated:  // caplen < len: already in truncated_records
        return false;
    }
    const size_t layers_bytes = static_cast<size_t>(opt_.user_layer_bytes) +
                                static_cast<size_t>(opt_.tail_layer_bytes);
    if (udp.size < layers_bytes) {
      ++stats_.malformed;
      return false;
    }
    ++stats_.udp_packets;
    out.data = udp.payload + opt_.user_layer_bytes;
    out.size = udp.size - layers_bytes;
    out.src_port = udp.src_port;
    out.dst_port = udp.dst_port;
    out.src_ip = udp.src_ip;
    // Opened with nanosecond precision, so tv_usec holds nanoseconds.
    out.capture_ns = static_cast<int64_t>(header.ts.tv_sec) * kNsPerSecond +
                     static_cast<int64_t>(header.ts.tv_usec);
    out.position = stats_.records;
    return true;
  }

  pcap_t* pcap_;
  int dlt_;
  std::string path_;
  PcapOptions opt_;
  SourceStats stats_;
  bool done_ = false;
};

}  // namespace

std::unique_ptr<PacketSource> open_pcap(const std::string& path, const PcapOptions& opt) {
  if (opt.user_layer_bytes < 0 || opt.tail_layer_bytes < 0)
    throw Error(path + ": user_layer_bytes and tail_layer_bytes must be >= 0");
  char errbuf[PCAP_ERRBUF_SIZE] = {};
  pcap_t* pcap =
      pcap_open_offline_with_tstamp_precision(path.c_str(), PCAP_TSTAMP_PRECISION_NANO, errbuf);
  if (pcap == nullptr) throw Error("cannot open capture '" + path + "': " + errbuf);
  const int dlt = pcap_datalink(pcap);
  if (!supported_dlt(dlt)) {
    pcap_close(pcap);
    throw Error(path + ": unsupported link type " + std::to_string(dlt) + " (" + dlt_name(dlt) +
                "); supported: EN10MB (with 802.1Q/QinQ), LINUX_SLL, LINUX_SLL2, RAW, IPV4, "
                "NULL, LOOP");
  }
  return std::make_unique<PcapSource>(pcap, path, opt);
}

}  // namespace lidarnn
