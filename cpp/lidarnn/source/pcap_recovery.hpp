// Reading on where libpcap stops. libpcap reads every capture first; only after it returns an
// error does the recovery pass look at the raw file: a classic pcap record whose header lies is
// skipped to the next plausible record header (libpcap then reads on from there), and a pcapng
// file libpcap refuses part-way (interfaces of different snaplen or link type, a damaged block)
// is read on block by block here.
#pragma once

#include <cstdint>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

namespace lidarnn::recovery {

/// libpcap's largest snaplen (MAXIMUM_SNAPLEN): no plausible record is longer.
inline constexpr uint32_t kMaxRecordBytes = 262144;

/// What a raw capture file starts with.
enum class FileFormat { kClassic, kPcapng, kOther };
FileFormat file_format(std::FILE* f);

/// The classic pcap file header, as the recovery pass needs it.
struct ClassicHeader {
  bool swapped = false;                      ///< fields in the other byte order
  bool nanoseconds = false;                  ///< sub-second field in ns (magic A1B23C4D), else us
  uint32_t snaplen_bytes = kMaxRecordBytes;  ///< 0 or above the maximum read as the maximum
};
/// Reads the 24-byte header at offset 0; false if `f` holds no classic pcap.
bool read_classic_header(std::FILE* f, ClassicHeader& out);

/// Offset of the first plausible record header at or after `from`, or -1 if none. Plausible:
/// sub-second field in range, caplen <= snaplen, caplen <= len <= kMaxRecordBytes, seconds
/// within kResyncWindowS of `ref_sec` (the last good record's; < 0: unknown), the whole record
/// inside the file, and the next header plausible too (seconds near this one's) or the file
/// ending right after the record.
inline constexpr int64_t kResyncWindowS = 86400;
int64_t find_classic_record(std::FILE* f, int64_t from, const ClassicHeader& h, int64_t ref_sec);

/// One packet block of a pcapng file.
struct NgPacket {
  int dlt = 0;  ///< the interface's link type, as pcap_datalink reports it (DLT_*)
  int64_t stamp_ns = 0;
  uint32_t caplen = 0, len = 0;
  const uint8_t* data = nullptr;  ///< valid until the next call
};

/// pcapng read block by block (Section Header, Interface Description, Enhanced / Simple /
/// obsolete Packet blocks; others skipped), each interface with its own link type, snaplen and
/// time resolution. A block whose lengths do not hold is skipped to the next plausible block
/// header (`capture_resyncs`, `capture_skipped_bytes`); a packet block naming an undeclared
/// interface or longer than kMaxRecordBytes is skipped (`pcapng_bad_packets`). Memory: one
/// packet (<= kMaxRecordBytes) and one interface block (<= kMaxInterfaceBlockBytes).
class PcapngReader {
 public:
  static constexpr uint32_t kMaxInterfaceBlockBytes = 65536;
  /// `f` is read from offset 0 (not owned). Packet blocks that end at or before `resume_offset`
  /// were delivered already (by libpcap): only their sections and interfaces are taken.
  PcapngReader(std::FILE* f, int64_t resume_offset, std::map<std::string, int64_t>& counters);
  /// Next packet; false at the end of the file, or where it ends inside a block (truncated()).
  bool next(NgPacket& out);
  bool truncated() const { return !truncation_.empty(); }
  const std::string& truncation() const { return truncation_; }

 private:
  struct Interface {
    int dlt = 0;
    uint32_t snaplen_bytes = kMaxRecordBytes;
    uint64_t units_per_s = 1'000'000;  ///< if_tsresol
    int64_t offset_s = 0;              ///< if_tsoffset
  };
  struct Block {
    int64_t at = 0;  ///< file offset
    uint32_t type = 0, total = 0;
    bool swapped = false;  ///< its section's byte order (a Section Header Block sets its own)
  };
  bool block_at(int64_t off, Block& b);
  bool resync();
  void take_interface(const Block& b);
  bool take_packet(const Block& b, NgPacket& out);
  bool bad_packet();

  std::FILE* f_;
  int64_t size_ = 0, pos_ = 0, resume_;
  bool swapped_ = false;
  std::vector<Interface> interfaces_;
  std::vector<uint8_t> buf_;
  int64_t last_stamp_ns_ = 0;
  std::map<std::string, int64_t>& counters_;
  std::string truncation_;
};

}  // namespace lidarnn::recovery
