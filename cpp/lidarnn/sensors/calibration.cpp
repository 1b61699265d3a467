#include "lidarnn/sensors/calibration.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numeric>
#include <sstream>

#include "lidarnn/error.hpp"

namespace lidarnn {

std::vector<uint8_t> Calibration::ring_of_channel() const {
  const int n = channels();
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return vertical_deg[a] < vertical_deg[b]; });
  std::vector<uint8_t> ring(n);
  for (int r = 0; r < n; ++r) ring[order[r]] = static_cast<uint8_t>(r);
  return ring;
}

std::vector<int32_t> Calibration::horizontal_cdeg() const {
  std::vector<int32_t> h(channels(), 0);
  for (size_t c = 0; c < horizontal_deg.size() && c < h.size(); ++c)
    h[c] = static_cast<int32_t>(((std::lround(horizontal_deg[c] * 100.0) % 36000) + 36000) % 36000);
  return h;
}

Calibration read_angle_csv(const std::string& path, int expected_channels) {
  std::ifstream in(path);
  if (!in) throw Error("cannot open calibration file '" + path + "'");
  Calibration cal;
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    std::replace(line.begin(), line.end(), ',', ' ');
    std::replace(line.begin(), line.end(), '\t', ' ');
    std::replace(line.begin(), line.end(), '\r', ' ');
    std::istringstream ss(line);
    double v = 0, h = 0;
    if (!(ss >> v)) {
      if (line.find_first_not_of(' ') == std::string::npos) continue;  // blank line
      throw Error(path + ":" + std::to_string(lineno) + ": expected a vertical angle in degrees");
    }
    if (!(ss >> h)) h = 0;
    if (!std::isfinite(v) || std::abs(v) > 90 || !std::isfinite(h) || std::abs(h) > 180)
      throw Error(path + ":" + std::to_string(lineno) + ": angle out of range");
    cal.vertical_deg.push_back(v);
    cal.horizontal_deg.push_back(h);
  }
  if (expected_channels > 0 && cal.channels() != expected_channels)
    throw Error(path + ": " + std::to_string(cal.channels()) + " angles, expected " +
                std::to_string(expected_channels));
  cal.source = "file:" + path;
  return cal;
}

}  // namespace lidarnn
