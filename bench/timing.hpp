// Timing helpers shared by the C++ bench tools (nn_query, odometry_stages, nanoflann_peer).
#pragma once

#include <algorithm>
#include <chrono>
#include <vector>

namespace lidarnn_bench {

using Clock = std::chrono::steady_clock;

inline double ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

/// The upper median (0 for none): what every bench table reports.
inline double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace lidarnn_bench
