#include "lidarnn/convert/convert.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace lidarnn {

namespace {
// theta = alpha + h (mod 36000) without a division: both are already in 0..35999
inline int add_az(int a, int h) {
  const int s = a + h;
  return s >= fixed::kAzimuthSteps ? s - fixed::kAzimuthSteps : s;
}
}  // namespace

void convert_float(const ConversionTables& t, const uint16_t* raw, const uint8_t* chan,
                   const uint16_t* az_cdeg, size_t n, float* xyz_m) {
  const float* cw = t.cw_m.data();
  const float* sw = t.sw_m.data();
  const float* ca = t.cos_az.data();
  const float* sa = t.sin_az.data();
  const int32_t* h = t.h_cdeg.data();
  const float rx = t.rx_m, rz = t.rz_m;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (size_t i = 0; i < n; ++i) {
    const int c = chan[i], a = az_cdeg[i], th = add_az(a, h[c]);
    const float r = static_cast<float>(raw[i]);
    const float rxy = r * cw[c];
    float* o = xyz_m + 3 * i;
    o[0] = rxy * ca[th] + rx * ca[a];
    o[1] = -(rxy * sa[th]) - rx * sa[a];
    o[2] = r * sw[c] + rz;
    if (raw[i] == 0) o[0] = o[1] = o[2] = nan;  // no return: the cell is invalid
  }
}

void convert_fixed(const ConversionTables& t, const uint16_t* raw, const uint8_t* chan,
                   const uint16_t* az_cdeg, size_t n, int32_t* xyz_mm) {
  const int32_t* h = t.h_cdeg.data();
  const bool no_offsets =
      std::all_of(t.h_cdeg.begin(), t.h_cdeg.end(), [](int32_t v) { return v == 0; });
  if (no_offsets) {
    // theta == alpha (RS-16): the same kernel with one look-up; the compiler folds the two
    // products sharing COS(alpha), bit for bit the same result
    for (size_t i = 0; i < n; ++i) {
      const fixed::TrigCoef tr = t.trig_q[az_cdeg[i]];
      const fixed::Xyz32 p = fixed::convert(raw[i], t.ch_q[chan[i]], tr, tr, t.rx_q, t.rz_q);
      xyz_mm[3 * i] = p.x;
      xyz_mm[3 * i + 1] = p.y;
      xyz_mm[3 * i + 2] = p.z;
    }
    return;
  }
  for (size_t i = 0; i < n; ++i) {
    const int c = chan[i], a = az_cdeg[i];
    const fixed::Xyz32 p =
        fixed::convert(raw[i], t.ch_q[c], t.trig_q[add_az(a, h[c])], t.trig_q[a], t.rx_q, t.rz_q);
    xyz_mm[3 * i] = p.x;
    xyz_mm[3 * i + 1] = p.y;
    xyz_mm[3 * i + 2] = p.z;
  }
}

void convert_reference(const Calibration& cal, uint16_t raw, int chan, int az_cdeg,
                       double xyz_m[3]) {
  const double deg = M_PI / 180.0;
  const double r = raw * cal.distance_resolution_m;
  const double w = cal.vertical_deg[chan] * deg;
  const double alpha = az_cdeg * 0.01 * deg;
  const double h_cdeg = chan < static_cast<int>(cal.horizontal_deg.size())
                            ? static_cast<double>(std::lround(cal.horizontal_deg[chan] * 100.0))
                            : 0.0;  // the packets' 0.01 deg grid, as horizontal_cdeg()
  const double theta = alpha + h_cdeg * 0.01 * deg;
  xyz_m[0] = r * std::cos(w) * std::cos(theta) + cal.rx_m * std::cos(alpha);
  xyz_m[1] = -r * std::cos(w) * std::sin(theta) - cal.rx_m * std::sin(alpha);
  xyz_m[2] = r * std::sin(w) + cal.rz_m;
}

}  // namespace lidarnn
