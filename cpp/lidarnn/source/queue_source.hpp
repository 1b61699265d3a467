// A source fed from outside: packets pushed by another reader (ROS 2 bags read in Python with
// rosbags, tests) through a callback that returns the next one.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/source/source.hpp"

namespace lidarnn {

struct FedPacket {
  std::vector<uint8_t> payload;
  int64_t capture_ns = 0;
  uint16_t dst_port = 0;  ///< 0 = unknown (bags have no ports): the content decides
};

/// `pull` fills the next packet and returns true, or returns false at the end.
std::unique_ptr<PacketSource> make_fed_source(std::function<bool(FedPacket&)> pull,
                                              std::string description);

}  // namespace lidarnn
