#include "lidarnn/source/raw_payload.hpp"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <vector>

#include "lidarnn/error.hpp"

namespace lidarnn {

namespace {

constexpr size_t kVelodyneBytes = 1206;
constexpr size_t kRoboSenseBytes = 1248;

bool velodyne_like(const uint8_t* p, size_t n) {
  if (n < kVelodyneBytes) return false;
  for (size_t b = 0; b < 12; ++b)
    if (p[100 * b] != 0xFF || p[100 * b + 1] != 0xEE) return false;
  return true;
}

bool robosense_like(const uint8_t* p, size_t n) {
  static const uint8_t msop[2] = {0x55, 0xAA}, difop[4] = {0xA5, 0xFF, 0x00, 0x5A};
  return n >= kRoboSenseBytes && (std::memcmp(p, msop, 2) == 0 || std::memcmp(p, difop, 4) == 0);
}

size_t recognise(const uint8_t* p, size_t n) {
  if (velodyne_like(p, n)) return kVelodyneBytes;
  if (robosense_like(p, n)) return kRoboSenseBytes;
  return 0;
}

class RawPayloadSource final : public PacketSource {
 public:
  RawPayloadSource(std::ifstream in, std::string path, size_t payload)
      : in_(std::move(in)), path_(std::move(path)), buf_(payload) {}

  bool next(Packet& out) override {
    if (!in_) return false;
    in_.read(reinterpret_cast<char*>(buf_.data()), static_cast<std::streamsize>(buf_.size()));
    const size_t got = static_cast<size_t>(in_.gcount());
    if (got == 0) return false;
    ++stats_.records;
    stats_.bytes_read = std::max<int64_t>(stats_.bytes_read, 0) + static_cast<int64_t>(got);
    if (got < buf_.size()) {  // a cut last payload: counted, not delivered
      stats_.truncated_file = true;
      stats_.truncation = path_ + ": ends inside payload " + std::to_string(stats_.records) + " (" +
                          std::to_string(got) + " of " + std::to_string(buf_.size()) + " bytes)";
      return false;
    }
    ++stats_.udp_packets;
    out = Packet{};
    out.data = buf_.data();
    out.size = buf_.size();
    out.position = stats_.records;
    return true;
  }
  const SourceStats& stats() const override { return stats_; }
  std::string describe() const override {
    return "raw payloads '" + path_ + "' (" + std::to_string(buf_.size()) + " bytes each)";
  }

 private:
  std::ifstream in_;
  std::string path_;
  std::vector<uint8_t> buf_;
  SourceStats stats_;
};

std::vector<uint8_t> head(const std::string& path, size_t n) {
  std::ifstream in(path, std::ios::binary);
  std::vector<uint8_t> b(n);
  if (!in) return {};
  in.read(reinterpret_cast<char*>(b.data()), static_cast<std::streamsize>(n));
  b.resize(static_cast<size_t>(in.gcount()));
  return b;
}

}  // namespace

bool looks_like_raw_payloads(const std::string& path) {
  const auto b = head(path, kRoboSenseBytes);
  return recognise(b.data(), b.size()) != 0;
}

std::unique_ptr<PacketSource> open_raw_payloads(const std::string& path, size_t payload_bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open '" + path + "'");
  if (payload_bytes == 0) {
    const auto b = head(path, kRoboSenseBytes);
    payload_bytes = recognise(b.data(), b.size());
    if (payload_bytes == 0)
      throw Error("'" + path +
                  "': neither a capture (pcap/pcapng) nor raw sensor payloads "
                  "(no Velodyne FF EE blocks, no RoboSense magic at the start)");
  }
  return std::make_unique<RawPayloadSource>(std::move(in), path, payload_bytes);
}

}  // namespace lidarnn
