// open_pcap: pcap / pcapng files through libpcap, UDP payloads out via parse_link.
#include <pcap/pcap.h>

#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <utility>

#include "lidarnn/error.hpp"
#include "lidarnn/source/pcap_recovery.hpp"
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

// libpcap reads every record; where it gives up (a record header that lies, a pcapng it
// refuses), the recovery pass (pcap_recovery.hpp) reads on past it, and the good records after
// the damage are kept.
class PcapSource final : public PacketSource {
 public:
  PcapSource(pcap_t* pcap, std::string path, const PcapOptions& opt)
      : pcap_(pcap), dlt_(pcap_datalink(pcap)), path_(std::move(path)), opt_(opt) {
    std::FILE* f = pcap_file(pcap_);
    record_start_ = f != nullptr ? ftello(f) : -1;  // -1: not seekable, no recovery
    if (record_start_ >= 0) {
      format_ = recovery::file_format(f);
      if (fseeko(f, record_start_, SEEK_SET) != 0) record_start_ = -1;
    }
  }
  ~PcapSource() override { pcap_close(pcap_); }
  PcapSource(const PcapSource&) = delete;
  PcapSource& operator=(const PcapSource&) = delete;

  bool next(Packet& out) override {
    while (!done_) {
      if (ng_) return next_from_pcapng(out);
      pcap_pkthdr* header = nullptr;
      const u_char* data = nullptr;
      const int rc = pcap_next_ex(pcap_, &header, &data);
      if (rc == PCAP_ERROR_BREAK) {  // clean end of file
        done_ = true;
        break;
      }
      if (rc == PCAP_ERROR) {  // short or corrupt record: read on past it, never throw
        done_ = !recover(pcap_geterr(pcap_));
        continue;
      }
      if (rc != 1) continue;  // 0 = live-capture timeout; offline files do not produce it
      if (!told_its_length(*header)) {
        done_ = !resync_classic("record header claims " + std::to_string(record_claim_bytes_) +
                                " bytes, more than the snaplen");
        continue;
      }
      last_sec_ = static_cast<int64_t>(header->ts.tv_sec);
      // Opened with nanosecond precision, so tv_usec holds nanoseconds.
      const int64_t stamp_ns = static_cast<int64_t>(header->ts.tv_sec) * kNsPerSecond +
                               static_cast<int64_t>(header->ts.tv_usec);
      if (deliver(dlt_, stamp_ns, header->caplen, header->len, data, out)) return true;
    }
    return false;
  }

  const SourceStats& stats() const override { return stats_; }

  std::string describe() const override {
    return "pcap '" + path_ + "' (link type " + dlt_name(dlt_) + ")";
  }

 private:
  // A classic record libpcap read whole took 16 + caplen bytes of the file; one whose header
  // claimed more than the snaplen (libpcap reads the snaplen and skips the rest, records after
  // it included) lied about its length. Advances record_start_ past a good record.
  bool told_its_length(const pcap_pkthdr& header) {
    if (record_start_ < 0) return true;
    const int64_t end = ftello(pcap_file(pcap_));
    if (format_ == recovery::FileFormat::kClassic && end != record_start_ + 16 + header.caplen) {
      record_claim_bytes_ = end - record_start_ - 16;
      return false;
    }
    record_start_ = end;
    return true;
  }

  // libpcap gave up at record_start_: false if nothing readable follows (the file is cut).
  bool recover(const std::string& why) {
    if (record_start_ < 0) return end_truncated(why);
    if (format_ == recovery::FileFormat::kPcapng) {
      // libpcap takes one link type and snaplen for all interfaces; read the rest ourselves
      ng_ = std::make_unique<recovery::PcapngReader>(pcap_file(pcap_), record_start_,
                                                     stats_.counters);
      stats_.counters["pcapng_fallback"] = 1;
      return true;
    }
    if (format_ == recovery::FileFormat::kClassic) return resync_classic(why);
    return end_truncated(why);
  }

  // Skips the record at record_start_ to the next plausible record header; libpcap reads on
  // from there.
  bool resync_classic(const std::string& why) {
    std::FILE* f = pcap_file(pcap_);
    recovery::ClassicHeader h;
    if (!recovery::read_classic_header(f, h)) return end_truncated(why);
    const int64_t at =
        recovery::find_classic_record(f, record_start_ + 1, h, stats_.records > 0 ? last_sec_ : -1);
    if (at < 0 || fseeko(f, at, SEEK_SET) != 0) return end_truncated(why);
    stats_.counters["capture_resyncs"] += 1;
    stats_.counters["capture_skipped_bytes"] += at - record_start_;
    record_start_ = at;
    return true;
  }

  bool next_from_pcapng(Packet& out) {
    recovery::NgPacket p;
    while (ng_->next(p))
      if (deliver(p.dlt, p.stamp_ns, p.caplen, p.len, p.data, out)) return true;
    done_ = true;
    if (ng_->truncated()) end_truncated(ng_->truncation());
    return false;
  }

  bool end_truncated(const std::string& why) {
    stats_.truncated_file = true;
    stats_.truncation = path_ + ": capture ends inside record " +
                        std::to_string(stats_.records + 1) + " (" + why + ")";
    return false;
  }

  // Counts one record; true if it yields a UDP payload (filled into `out`).
  bool deliver(int dlt, int64_t stamp_ns, uint32_t caplen, uint32_t len, const u_char* data,
               Packet& out) {
    ++stats_.records;
    stats_.bytes_read = record_start_;  // where the next record starts (-1: not seekable)
    if (caplen < len) ++stats_.truncated_records;
    if (dlt != dlt_ && !supported_dlt(dlt)) {  // a pcapng interface of another kind
      ++stats_.non_udp;
      return false;
    }
    UdpView udp;
    switch (parse_link(dlt, data, caplen, len, udp)) {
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
    const size_t layers_bytes =
        static_cast<size_t>(opt_.user_layer_bytes) + static_cast<size_t>(opt_.tail_layer_bytes);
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
    out.capture_ns = stamp_ns;
    out.position = stats_.records;
    return true;
  }

  pcap_t* pcap_;
  int dlt_;
  std::string path_;
  PcapOptions opt_;
  SourceStats stats_;
  bool done_ = false;
  int64_t record_start_ = -1;  // file offset of the next record libpcap reads
  int64_t last_sec_ = 0;       // seconds of the last good record: a resync looks near it
  int64_t record_claim_bytes_ = 0;
  recovery::FileFormat format_ = recovery::FileFormat::kOther;
  std::unique_ptr<recovery::PcapngReader> ng_;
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
