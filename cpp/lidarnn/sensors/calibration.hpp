// Per-sensor calibration: what the converter needs to turn (raw distance, channel, azimuth) into
// x, y, z. Filled from the sensor's own packets (DIFOP), a vendor file, or documented defaults.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace lidarnn {

struct Calibration {
  std::vector<double> vertical_deg;    ///< per channel, elevation, positive up
  std::vector<double> horizontal_deg;  ///< per channel, added to the encoder azimuth (clockwise)
  double distance_resolution_m = 0.005;
  double rx_m = 0.0;  ///< lens centre off the rotation axis, turns with the head (x at azimuth 0)
  double rz_m = 0.0;  ///< lens centre height above the sensor origin
  std::string source = "default";  ///< "difop", "file:<path>", "default"

  int channels() const { return static_cast<int>(vertical_deg.size()); }
  /// Ring of each channel: rank of its vertical angle ascending (ring 0 = lowest), ties by channel,
  /// as rs_driver and ros_rslidar number them.
  std::vector<uint8_t> ring_of_channel() const;
  /// Horizontal offsets as the packets' 0.01 deg grid (rounded), as rs_driver applies them.
  std::vector<int32_t> horizontal_cdeg() const;
};

/// Vendor `angle.csv` (RS-16/RS-32, ros_rslidar): one vertical angle per line, optionally
/// "vertical,horizontal"; CRLF accepted. Helios CSV ("vert,horiz" per line) is the same format.
/// Throws lidarnn::Error naming the file and line on bad content.
Calibration read_angle_csv(const std::string& path, int expected_channels);

}  // namespace lidarnn
