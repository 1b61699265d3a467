#include "lidarnn/source/pcap_recovery.hpp"

#include <pcap/pcap.h>

#include <algorithm>
#include <cstdlib>
#include <limits>

namespace lidarnn::recovery {
namespace {

constexpr uint32_t kClassicMagicUs = 0xA1B2C3D4, kClassicMagicNs = 0xA1B23C4D;
constexpr uint32_t kShb = 0x0A0D0D0A, kIdb = 1, kPb = 2, kSpb = 3, kNrb = 4, kIsb = 5, kEpb = 6;
constexpr uint32_t kByteOrderMagic = 0x1A2B3C4D;
constexpr size_t kClassicFileHeader = 24, kRecordHeader = 16, kBlockHeader = 12;
constexpr size_t kScanChunk = 65536;  // the resynchronising scans read the file in such pieces

uint32_t rd32(const uint8_t* p, bool swapped) {
  const uint32_t v =
      uint32_t{p[0]} | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
  return swapped ? __builtin_bswap32(v) : v;
}
uint16_t rd16(const uint8_t* p, bool swapped) {
  const uint16_t v = static_cast<uint16_t>(p[0] | (p[1] << 8));
  return swapped ? __builtin_bswap16(v) : v;
}

int64_t file_size(std::FILE* f) {
  if (fseeko(f, 0, SEEK_END) != 0) return -1;
  return ftello(f);
}

bool read_at(std::FILE* f, int64_t off, void* dst, size_t n) {
  return fseeko(f, off, SEEK_SET) == 0 && std::fread(dst, 1, n, f) == n;
}

struct RecordHeader {
  int64_t sec = 0;
  uint32_t caplen = 0;
};

bool plausible_record(const uint8_t* p, const ClassicHeader& h, int64_t ref_sec,
                      RecordHeader& out) {
  const uint32_t sec = rd32(p, h.swapped), sub = rd32(p + 4, h.swapped);
  const uint32_t caplen = rd32(p + 8, h.swapped), len = rd32(p + 12, h.swapped);
  if (sub >= (h.nanoseconds ? 1'000'000'000u : 1'000'000u)) return false;
  if (len == 0 || len > kMaxRecordBytes || caplen > len || caplen > h.snaplen_bytes) return false;
  if (ref_sec >= 0 && std::llabs(int64_t{sec} - ref_sec) > kResyncWindowS) return false;
  out = {sec, caplen};
  return true;
}

// The record at `at` (header plausible) ends inside the file and is followed by a plausible
// header or by the end of the file.
bool chained(std::FILE* f, int64_t at, const RecordHeader& r, int64_t size,
             const ClassicHeader& h) {
  const int64_t next = at + static_cast<int64_t>(kRecordHeader) + r.caplen;
  if (next > size) return false;
  if (next + static_cast<int64_t>(kRecordHeader) > size) return true;  // the file ends there
  uint8_t p[kRecordHeader];
  RecordHeader unused;
  return read_at(f, next, p, kRecordHeader) && plausible_record(p, h, r.sec, unused);
}

// pcapng LINKTYPE_* -> the DLT_* pcap_datalink reports (they differ for raw IP only among the
// link types parse_link reads).
int dlt_of_linktype(uint16_t linktype) { return linktype == 101 ? DLT_RAW : linktype; }

uint32_t min_block_bytes(uint32_t type) {
  switch (type) {
    case kShb:
      return 28;
    case kIdb:
      return 20;
    case kEpb:
    case kPb:
      return 32;
    case kIsb:
      return 24;
    case kSpb:
    case kNrb:
      return 16;
    default:
      return kBlockHeader;
  }
}

bool known_block(uint32_t type) {
  return type == kShb || type == kIdb || type == kPb || type == kSpb || type == kNrb ||
         type == kIsb || type == kEpb;
}

// if_tsresol: 10^-r s, or 2^-r s with the top bit set; 0 for a value we cannot represent.
uint64_t units_per_second(uint8_t r) {
  if (r & 0x80) return (r & 0x7F) <= 63 ? uint64_t{1} << (r & 0x7F) : 0;
  if (r > 19) return 0;
  uint64_t u = 1;
  for (int i = 0; i < r; ++i) u *= 10;
  return u;
}

// ts units of 1/units_per_s s since offset_s, in ns; saturated at the int64 range.
int64_t stamp_ns(uint64_t ts, uint64_t units_per_s, int64_t offset_s) {
  constexpr int64_t kNs = 1'000'000'000;
  const uint64_t whole_s = ts / units_per_s, frac = ts % units_per_s;
  // frac < units_per_s: exact in integers up to ns resolution, finer ones through long double
  const int64_t frac_ns = units_per_s <= uint64_t{kNs}
                              ? static_cast<int64_t>(frac * uint64_t{kNs} / units_per_s)
                              : static_cast<int64_t>(static_cast<long double>(frac) * kNs /
                                                     static_cast<long double>(units_per_s));
  int64_t t = 0;
  if (whole_s > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()) ||
      __builtin_add_overflow(static_cast<int64_t>(whole_s), offset_s, &t) ||
      __builtin_mul_overflow(t, kNs, &t) || __builtin_add_overflow(t, frac_ns, &t))
    return std::numeric_limits<int64_t>::max();
  return t;
}

}  // namespace

FileFormat file_format(std::FILE* f) {
  uint8_t m[4];
  if (!read_at(f, 0, m, 4)) return FileFormat::kOther;
  const uint32_t le = rd32(m, false), be = rd32(m, true);
  if (le == kShb) return FileFormat::kPcapng;
  for (uint32_t magic : {kClassicMagicUs, kClassicMagicNs})
    if (le == magic || be == magic) return FileFormat::kClassic;
  return FileFormat::kOther;
}

bool read_classic_header(std::FILE* f, ClassicHeader& out) {
  uint8_t h[kClassicFileHeader];
  if (!read_at(f, 0, h, sizeof h)) return false;
  const uint32_t le = rd32(h, false);
  out.swapped = le != kClassicMagicUs && le != kClassicMagicNs;
  const uint32_t magic = rd32(h, out.swapped);
  if (magic != kClassicMagicUs && magic != kClassicMagicNs) return false;
  out.nanoseconds = magic == kClassicMagicNs;
  const uint32_t snaplen = rd32(h + 16, out.swapped);
  out.snaplen_bytes = snaplen == 0 || snaplen > kMaxRecordBytes ? kMaxRecordBytes : snaplen;
  return true;
}

int64_t find_classic_record(std::FILE* f, int64_t from, const ClassicHeader& h, int64_t ref_sec) {
  const int64_t size = file_size(f);
  std::vector<uint8_t> buf(kScanChunk + kRecordHeader);
  for (int64_t base = std::max<int64_t>(from, kClassicFileHeader);
       base + static_cast<int64_t>(kRecordHeader) <= size; base += kScanChunk) {
    const size_t n = static_cast<size_t>(std::min<int64_t>(buf.size() - 1, size - base));
    if (!read_at(f, base, buf.data(), n)) return -1;
    for (size_t i = 0; i < kScanChunk && i + kRecordHeader <= n; ++i) {
      RecordHeader r;
      if (plausible_record(buf.data() + i, h, ref_sec, r) &&
          chained(f, base + static_cast<int64_t>(i), r, size, h))
        return base + static_cast<int64_t>(i);
    }
  }
  return -1;
}

PcapngReader::PcapngReader(std::FILE* f, int64_t resume_offset,
                           std::map<std::string, int64_t>& counters)
    : f_(f), size_(file_size(f)), resume_(resume_offset), counters_(counters) {}

// A block whose length fields hold: at least the type's fixed part, a multiple of 4, inside
// the file, and the trailing copy of the length equal to the leading one.
bool PcapngReader::block_at(int64_t off, Block& b) {
  uint8_t h[kBlockHeader], t[4];
  if (off + static_cast<int64_t>(kBlockHeader) > size_ || !read_at(f_, off, h, sizeof h))
    return false;
  b.at = off;
  b.swapped = swapped_;
  if (rd32(h, false) == kShb) {  // the type reads the same in both orders; the magic decides
    if (rd32(h + 8, false) == kByteOrderMagic)
      b.swapped = false;
    else if (rd32(h + 8, true) == kByteOrderMagic)
      b.swapped = true;
    else
      return false;
  }
  b.type = rd32(h, b.swapped);
  b.total = rd32(h + 4, b.swapped);
  if (b.total < min_block_bytes(b.type) || b.total % 4 != 0 || off + b.total > size_) return false;
  return read_at(f_, off + b.total - 4, t, 4) && rd32(t, b.swapped) == b.total;
}

bool PcapngReader::next(NgPacket& out) {
  while (pos_ < size_) {
    Block b;
    if (!block_at(pos_, b)) {
      if (!resync()) return false;
      continue;
    }
    pos_ += b.total;
    if (b.type == kShb) {
      swapped_ = b.swapped;
      interfaces_.clear();  // interface numbers restart in every section
    } else if (b.type == kIdb) {
      take_interface(b);
    } else if ((b.type == kEpb || b.type == kPb || b.type == kSpb) && b.at + b.total > resume_) {
      if (take_packet(b, out)) return true;
    }  // statistics, name resolution, custom and unknown blocks: nothing to read
  }
  return false;
}

// Scans on from the damaged block, 4 bytes at a time (blocks are 32-bit aligned), for a block
// of a known type whose lengths hold.
bool PcapngReader::resync() {
  const int64_t bad = pos_;
  std::vector<uint8_t> buf(kScanChunk + 8);
  for (int64_t base = bad + 4; base + static_cast<int64_t>(kBlockHeader) <= size_;
       base += kScanChunk) {
    const size_t n = static_cast<size_t>(std::min<int64_t>(buf.size(), size_ - base));
    if (!read_at(f_, base, buf.data(), n)) break;
    for (size_t i = 0; i < kScanChunk && i + 8 <= n; i += 4) {
      if (!known_block(rd32(buf.data() + i, swapped_))) continue;
      Block b;
      if (!block_at(base + static_cast<int64_t>(i), b)) continue;
      if (b.type == kEpb) {  // the commonest block: also its interface and captured length
        uint8_t e[20];
        if (!read_at(f_, b.at + 8, e, sizeof e) || rd32(e, b.swapped) >= interfaces_.size() ||
            rd32(e + 12, b.swapped) > b.total - 32)
          continue;
      }
      counters_["capture_resyncs"] += 1;
      counters_["capture_skipped_bytes"] += b.at - bad;
      pos_ = b.at;
      return true;
    }
  }
  truncation_ =
      "no complete pcapng block at offset " + std::to_string(bad) + " nor a plausible one after it";
  pos_ = size_;
  return false;
}

void PcapngReader::take_interface(const Block& b) {
  const size_t body = std::min<size_t>(b.total - kBlockHeader, kMaxInterfaceBlockBytes);
  buf_.resize(body);
  Interface i;
  if (!read_at(f_, b.at + 8, buf_.data(), body)) return;
  const uint8_t* p = buf_.data();
  i.dlt = dlt_of_linktype(rd16(p, b.swapped));
  const uint32_t snaplen = rd32(p + 4, b.swapped);
  i.snaplen_bytes = snaplen == 0 || snaplen > kMaxRecordBytes ? kMaxRecordBytes : snaplen;
  for (size_t off = 8; off + 4 <= body;) {  // options: code, length, value padded to 4 bytes
    const uint16_t code = rd16(p + off, b.swapped), len = rd16(p + off + 2, b.swapped);
    if (code == 0 || off + 4 + len > body) break;
    const uint8_t* v = p + off + 4;
    if (code == 9 && len >= 1 && units_per_second(v[0]) != 0)
      i.units_per_s = units_per_second(v[0]);
    if (code == 14 && len >= 8) {
      const uint64_t lo = rd32(v, b.swapped), hi = rd32(v + 4, b.swapped);
      i.offset_s = static_cast<int64_t>(b.swapped ? (lo << 32) | hi : (hi << 32) | lo);
    }
    off += 4 + ((len + 3u) & ~3u);
  }
  interfaces_.push_back(i);
}

bool PcapngReader::bad_packet() {
  counters_["pcapng_bad_packets"] += 1;
  return false;
}

bool PcapngReader::take_packet(const Block& b, NgPacket& out) {
  const uint32_t body = b.total - kBlockHeader;
  uint8_t h[20];
  uint32_t iface = 0, caplen = 0, len = 0;
  uint64_t ts = 0;
  bool stamped = true;
  size_t head = 20;
  if (b.type == kSpb) {  // no interface (0), no time stamp: the previous packet's
    if (!read_at(f_, b.at + 8, h, 4)) return bad_packet();
    len = rd32(h, b.swapped);
    caplen = std::min(len, body - 4);
    if (!interfaces_.empty()) caplen = std::min(caplen, interfaces_[0].snaplen_bytes);
    stamped = false;
    head = 4;
  } else {
    if (!read_at(f_, b.at + 8, h, sizeof h)) return bad_packet();
    iface = b.type == kPb ? rd16(h, b.swapped) : rd32(h, b.swapped);
    ts = (uint64_t{rd32(h + 4, b.swapped)} << 32) | rd32(h + 8, b.swapped);
    caplen = rd32(h + 12, b.swapped);
    len = rd32(h + 16, b.swapped);
  }
  if (iface >= interfaces_.size() || caplen > body - head || caplen > kMaxRecordBytes)
    return bad_packet();
  buf_.resize(caplen);
  if (!read_at(f_, b.at + 8 + static_cast<int64_t>(head), buf_.data(), caplen)) return bad_packet();
  const Interface& i = interfaces_[iface];
  if (stamped) {
    last_stamp_ns_ = stamp_ns(ts, i.units_per_s, i.offset_s);
  }
  out.dlt = i.dlt;
  out.stamp_ns = last_stamp_ns_;
  out.caplen = caplen;
  out.len = len;
  out.data = buf_.data();
  return true;
}

}  // namespace lidarnn::recovery
