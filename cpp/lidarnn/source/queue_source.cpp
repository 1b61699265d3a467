#include "lidarnn/source/queue_source.hpp"

namespace lidarnn {

namespace {

class FedSource final : public PacketSource {
 public:
  FedSource(std::function<bool(FedPacket&)> pull, std::string d)
      : pull_(std::move(pull)), describe_(std::move(d)) {}
  bool next(Packet& out) override {
    if (!pull_(cur_)) return false;
    ++stats_.records;
    ++stats_.udp_packets;
    out = Packet{};
    out.data = cur_.payload.data();
    out.size = cur_.payload.size();
    out.dst_port = cur_.dst_port;
    out.capture_ns = cur_.capture_ns;
    out.position = stats_.records;
    return true;
  }
  const SourceStats& stats() const override { return stats_; }
  std::string describe() const override { return describe_; }

 private:
  std::function<bool(FedPacket&)> pull_;
  std::string describe_;
  FedPacket cur_;
  SourceStats stats_;
};

}  // namespace

std::unique_ptr<PacketSource> make_fed_source(std::function<bool(FedPacket&)> pull,
                                              std::string description) {
  return std::make_unique<FedSource>(std::move(pull), std::move(description));
}

}  // namespace lidarnn
