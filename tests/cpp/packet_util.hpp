// Helpers for tests that build packets by hand and collect what a decoder emits.
#pragma once

#include <cstdint>
#include <vector>

#include "lidarnn/sensors/decoder.hpp"

namespace lidarnn_test {

struct Collect final : lidarnn::FiringSink {
  std::vector<lidarnn::Firing> firings;
  void on_firing(const lidarnn::Firing& f) override { firings.push_back(f); }
};

inline void put16(std::vector<uint8_t>& b, size_t off, int v) {  // big-endian, as RoboSense
  b[off] = static_cast<uint8_t>(v >> 8);
  b[off + 1] = static_cast<uint8_t>(v & 0xFF);
}

/// RoboSense MSOP blocks: FF EE, azimuth az0 + step * k, slot s = distance raw + s, intensity 3 s.
inline void fill_robosense_blocks(std::vector<uint8_t>& b, int az0, int step, uint16_t raw) {
  for (int k = 0; k < 12; ++k) {
    const size_t o = 42 + 100 * k;
    b[o] = 0xFF;
    b[o + 1] = 0xEE;
    put16(b, o + 2, (az0 + step * k) % 36000);
    for (int s = 0; s < 32; ++s) {
      put16(b, o + 4 + 3 * s, raw + s);
      b[o + 6 + 3 * s] = static_cast<uint8_t>(s * 3);
    }
  }
}

}  // namespace lidarnn_test
