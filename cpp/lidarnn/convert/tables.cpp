#include "lidarnn/convert/tables.hpp"

#include <cmath>

namespace lidarnn {

ConversionTables ConversionTables::build(const Calibration& cal) {
  using namespace fixed;
  ConversionTables t;
  t.channels = cal.channels();
  const double deg = M_PI / 180.0;
  const double res_m = cal.distance_resolution_m;
  const double res_mm = res_m * 1000.0;
  for (int c = 0; c < t.channels; ++c) {
    const double w = cal.vertical_deg[c] * deg;
    t.cw_m.push_back(static_cast<float>(res_m * std::cos(w)));
    t.sw_m.push_back(static_cast<float>(res_m * std::sin(w)));
    t.ch_q.push_back({static_cast<int32_t>(std::lround(res_mm * std::cos(w) * (1 << kChanFrac))),
                      static_cast<int32_t>(std::lround(res_mm * std::sin(w) * (1 << kChanFrac)))});
  }
  t.h_cdeg = cal.horizontal_cdeg();
  // the azimuth tables do not depend on the calibration: computed once per process
  static const ConversionTables trig = [] {
    ConversionTables a;
    a.cos_az.resize(kAzimuthSteps);
    a.sin_az.resize(kAzimuthSteps);
    a.trig_q.resize(kAzimuthSteps);
    for (int i = 0; i < kAzimuthSteps; ++i) {
      const double th = i * 0.01 * M_PI / 180.0;
      a.cos_az[i] = static_cast<float>(std::cos(th));
      a.sin_az[i] = static_cast<float>(std::sin(th));
      a.trig_q[i] = {static_cast<int32_t>(std::lround(std::cos(th) * (1 << kTrigFrac))),
                     static_cast<int32_t>(std::lround(std::sin(th) * (1 << kTrigFrac)))};
    }
    return a;
  }();
  t.cos_az = trig.cos_az;
  t.sin_az = trig.sin_az;
  t.trig_q = trig.trig_q;
  t.rx_m = static_cast<float>(cal.rx_m);
  t.rz_m = static_cast<float>(cal.rz_m);
  t.rx_q = static_cast<int32_t>(std::lround(cal.rx_m * 1000.0 * (1 << kRayFrac)));
  t.rz_q = static_cast<int32_t>(std::lround(cal.rz_m * 1000.0 * (1 << kRayFrac)));
  return t;
}

}  // namespace lidarnn
