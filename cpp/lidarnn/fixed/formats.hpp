// Fixed-point formats and integer kernels of the whole pipeline (paper §II-A, §II-C).
//
// This header is the single source of truth for the hardware twin: the C++ integer model and the
// RTL (hw/rtl) use these constants and kernels unchanged, and nothing here depends on the rest of
// the library. Every format is chosen for a Xilinx 7-series DSP48E1 (25 x 18 signed multiplier,
// 48-bit accumulator):
//
//   quantity                      type   scale (LSB)            range / width
//   raw distance                  u16    sensor unit (0.25/0.5/1 cm)   0..65535
//   channel coefficient  CW, SW   s25    mm per raw unit / 2^20   |res_mm * cos|sin w| * 2^20 <
//   2^24 ray length in xy      r_xy    s25    1/16 mm                  <= 655.35 m * 16e3 < 2^24
//   azimuth trig    COS, SIN      s24    1 / 2^22                 cos = 1.0 -> 4194304
//   lens offset RX, RZ            s25    1/16 mm
//   point coordinate    xyz_mm    s32    1 mm                     (sensor or world frame)
//   rotation R                    s25    1 / 2^23                 |R_ij| <= 1 -> 8388608
//   translation t                 s32    1/16 mm                  +-134 km
//   coordinate difference         s18    1 mm                     saturated to +-131.071 m
//   squared distance    sq_mm2    u37    1 mm^2                   3 * 131071^2 < 2^36
//
// Why these widths: the 200 squared-distance units of the 20 x 10 array dominate the DSP budget
// (XC7K325T: 840 DSP48E1). A unit costs 3 DSP48E1 only while each difference fits 18 bits signed
// (yosys 0.23; 19-24 bits take 6, and 200 x 6 does not fit), so differences are saturated to s18
// in millimetres. Saturation never changes which candidate is nearest when the true nearest
// neighbour is within 131 m per axis: every saturated candidate has a squared distance of at least
// 131071^2 mm^2, larger than any unsaturated one within a 131 m ball. The converter and the pose
// unit are single instances, so they may use wider products (two DSP48E1 per product) to keep the
// conversion error below 1 mm up to 200 m (worst case measured in tests/cpp/test_fixed.cpp).
//
// Rounding is always "add half, arithmetic shift right" (round half up), which is what the RTL
// does with one adder; C++ >> on negative signed values is arithmetic on every supported compiler
// (and guaranteed by C++20). Scaling up is written as a multiply by a power of two: a left shift
// of a negative value is undefined in C++17 (the RTL wires it as a shift; the value is the same).
#pragma once

#include <cstdint>

namespace lidarnn::fixed {

inline constexpr int kChanFrac = 20;  // CW/SW: mm per raw unit, 2^-20
inline constexpr int kRayFrac = 4;    // r_xy, RX, RZ, t: 2^-4 mm
inline constexpr int kTrigFrac = 22;  // COS/SIN of the azimuth
inline constexpr int kRotFrac = 23;   // rotation matrix entries
inline constexpr int kTransFrac = kRayFrac;
inline constexpr int kDiffBits = 18;  // signed width of one coordinate difference
inline constexpr int32_t kDiffMax = (1 << (kDiffBits - 1)) - 1;  // 131071 mm
inline constexpr int32_t kDiffMin = -kDiffMax;                   // symmetric: |d| fits 17 bits
inline constexpr int kAzimuthSteps = 36000;  // trig table entries: one per 0.01 deg

constexpr int64_t round_shift(int64_t v, int s) { return (v + (int64_t{1} << (s - 1))) >> s; }

/// Per-channel constants of the converter (paper: lambda, omega folded in at start-up, BRAM).
struct ChannelCoef {
  int32_t cw;  ///< round(res_mm * cos(omega) * 2^20)
  int32_t sw;  ///< round(res_mm * sin(omega) * 2^20)
};

/// Per-azimuth-step constants (0.01 deg steps, 36000 entries, BRAM).
struct TrigCoef {
  int32_t cos_q;  ///< round(cos(theta) * 2^22)
  int32_t sin_q;  ///< round(sin(theta) * 2^22)
};

struct Xyz32 {
  int32_t x, y, z;
  friend constexpr bool operator==(const Xyz32& a, const Xyz32& b) {
    return a.x == b.x && a.y == b.y && a.z == b.z;
  }
};

/// Coordinate conversion, the paper's three pipeline stages.
///   stage 1: r_xy = raw * CW (rounded to 1/16 mm),  z_acc = raw * SW
///   stage 2: x_acc = r_xy * COS(theta),  y_acc = -r_xy * SIN(theta)
///   stage 3: add the lens offset RX * (COS(alpha), -SIN(alpha)) and RZ; round to mm.
/// theta is the laser's azimuth (alpha plus the channel's horizontal offset), alpha the encoder
/// azimuth of the slot; the lens offset turns with the head, so it uses alpha (rs_driver).
constexpr Xyz32 convert(uint16_t raw, ChannelCoef ch, TrigCoef theta, TrigCoef alpha, int32_t rx_q,
                        int32_t rz_q) {
  const int64_t r_xy = round_shift(int64_t{raw} * ch.cw, kChanFrac - kRayFrac);
  const int64_t z_acc = int64_t{raw} * ch.sw;                              // mm * 2^20
  const int64_t x_acc = r_xy * theta.cos_q + int64_t{rx_q} * alpha.cos_q;  // mm * 2^26
  const int64_t y_acc = -(r_xy * theta.sin_q) - int64_t{rx_q} * alpha.sin_q;
  const int s = kRayFrac + kTrigFrac;
  return {static_cast<int32_t>(round_shift(x_acc, s)), static_cast<int32_t>(round_shift(y_acc, s)),
          static_cast<int32_t>(round_shift(
              z_acc + int64_t{rz_q} * (int64_t{1} << (kChanFrac - kRayFrac)), kChanFrac))};
}

/// Pose transform p_out = R p + t (paper eq. 3): R in 2^-23, t in 1/16 mm, p and result in mm.
struct PoseQ {
  int32_t r[9];  ///< row-major
  int32_t t[3];
};

constexpr Xyz32 transform(const PoseQ& T, Xyz32 p) {
  const int s = kRotFrac;
  int32_t out[3] = {0, 0, 0};
  for (int i = 0; i < 3; ++i) {
    const int64_t acc = int64_t{T.r[3 * i]} * p.x + int64_t{T.r[3 * i + 1]} * p.y +
                        int64_t{T.r[3 * i + 2]} * p.z +
                        int64_t{T.t[i]} * (int64_t{1} << (s - kTransFrac));
    out[i] = static_cast<int32_t>(round_shift(acc, s));
  }
  return {out[0], out[1], out[2]};
}

/// One coordinate difference as the distance unit sees it: computed exactly, saturated to s18.
constexpr int32_t sat_diff(int32_t a, int32_t b) {
  const int64_t d = int64_t{a} - int64_t{b};
  return d > kDiffMax ? kDiffMax : d < kDiffMin ? kDiffMin : static_cast<int32_t>(d);
}

/// The squared-distance unit (3 DSP48E1: three 18 x 18 squares in a cascade).
constexpr uint64_t sq_dist_mm2(Xyz32 q, Xyz32 b) {
  const int64_t dx = sat_diff(q.x, b.x), dy = sat_diff(q.y, b.y), dz = sat_diff(q.z, b.z);
  return static_cast<uint64_t>(dx * dx + dy * dy + dz * dz);
}

}  // namespace lidarnn::fixed
