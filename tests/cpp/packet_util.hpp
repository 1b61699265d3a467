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

}  // namespace lidarnn_test
