// A UDP payload as a source hands it over, with where and when it came from.
#pragma once

#include <cstddef>
#include <cstdint>

namespace lidarnn {

struct Packet {
  const uint8_t* data = nullptr;
  size_t size = 0;
  uint16_t src_port = 0, dst_port = 0;
  uint32_t src_ip = 0;  ///< host byte order; 0 if the source has no IP layer
  /// capture / receive time (pcap record, bag stamp, socket); 0: none (raw payload files)
  int64_t capture_ns = 0;
  int64_t position = 0;  ///< packet number in the source (1-based), for messages
};

}  // namespace lidarnn
