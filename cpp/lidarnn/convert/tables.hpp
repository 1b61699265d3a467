// Conversion tables built once from a calibration (paper §II-A: computed at start-up and kept in
// BRAM). The float tables feed the float path; the fixed tables are the integer model's (and the
// RTL ROMs', written by the hardware model) and use the formats of fixed/formats.hpp.
#pragma once

#include <cstdint>
#include <vector>

#include "lidarnn/fixed/formats.hpp"
#include "lidarnn/sensors/calibration.hpp"

namespace lidarnn {

struct ConversionTables {
  int channels = 0;
  // float path: metres per raw unit folded with cos/sin of the vertical angle
  std::vector<float> cw_m, sw_m;      // per channel
  std::vector<float> cos_az, sin_az;  // kAzimuthSteps entries (0.01 deg)
  std::vector<int32_t> h_cdeg;        // per channel horizontal offset, 0..35999
  float rx_m = 0, rz_m = 0;
  // fixed path
  std::vector<fixed::ChannelCoef> ch_q;  // per channel
  std::vector<fixed::TrigCoef> trig_q;   // kAzimuthSteps entries
  int32_t rx_q = 0, rz_q = 0;            // 1/16 mm

  static ConversionTables build(const Calibration& cal);
};

}  // namespace lidarnn
