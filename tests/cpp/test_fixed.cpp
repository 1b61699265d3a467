// The fixed-point formats: conversion error against float64, saturation, the squared-distance
// unit and the pose transform.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "lidarnn/convert/convert.hpp"
#include "lidarnn/fixed/formats.hpp"
#include "lidarnn/sensors/robosense/rs16.hpp"
#include "test_data.hpp"

using namespace lidarnn;

namespace {

Calibration factory_rs16(double res) {
  Calibration c;
  // ros_rslidar's factory angle.csv (spec §4)
  c.vertical_deg = {-14.9994, -12.9766, -10.9894, -8.9750, -6.9734, -4.9900, -2.9946, -0.9918,
                    14.9860,  12.9630,  10.9756,  8.9960,  6.9945,  5.0113,  2.9803,  1.0133};
  c.horizontal_deg.assign(16, 0.0);
  c.distance_resolution_m = res;
  c.rx_m = 0.03825;
  return c;
}

struct ErrorStats {
  double fixed_mm = 0, float_mm = 0;
  size_t n = 0;
};

// Worst conversion error over every channel, every 0.01 deg azimuth and ranges up to max_m.
ErrorStats sweep(const Calibration& cal, double max_m, int raw_step) {
  const ConversionTables t = ConversionTables::build(cal);
  ErrorStats e;
  const int raw_max = static_cast<int>(max_m / cal.distance_resolution_m);
  std::vector<uint16_t> raw, az;
  std::vector<uint8_t> ch;
  for (int c = 0; c < cal.channels(); ++c)
    for (int a = 0; a < 36000; a += 7)
      for (int r = 1; r <= raw_max; r += raw_step) {
        raw.push_back(static_cast<uint16_t>(r));
        ch.push_back(static_cast<uint8_t>(c));
        az.push_back(static_cast<uint16_t>(a));
      }
  // the far end exactly, on every azimuth
  for (int c = 0; c < cal.channels(); ++c)
    for (int a = 0; a < 36000; ++a) {
      raw.push_back(static_cast<uint16_t>(raw_max));
      ch.push_back(static_cast<uint8_t>(c));
      az.push_back(static_cast<uint16_t>(a));
    }
  std::vector<int32_t> q(3 * raw.size());
  std::vector<float> f(3 * raw.size());
  convert_fixed(t, raw.data(), ch.data(), az.data(), raw.size(), q.data());
  convert_float(t, raw.data(), ch.data(), az.data(), raw.size(), f.data());
  for (size_t i = 0; i < raw.size(); ++i) {
    double ref[3];
    convert_reference(cal, raw[i], ch[i], az[i], ref);
    double dq = 0, df = 0;
    for (int k = 0; k < 3; ++k) {
      dq += std::pow(q[3 * i + k] - ref[k] * 1000.0, 2);
      df += std::pow((f[3 * i + k] - ref[k]) * 1000.0, 2);
    }
    e.fixed_mm = std::max(e.fixed_mm, std::sqrt(dq));
    e.float_mm = std::max(e.float_mm, std::sqrt(df));
  }
  e.n = raw.size();
  return e;
}

}  // namespace

TEST(Fixed, ConversionErrorBelowOneMillimetreTo200m) {
  for (double res : {0.005, 0.01, 0.0025}) {
    const ErrorStats e = sweep(factory_rs16(res), 200.0, 977);
    RecordProperty("max_fixed_error_mm_res_" + std::to_string(res), std::to_string(e.fixed_mm));
    // 0.5 mm is the output rounding itself (|err| per axis <= 0.5 -> 0.87 mm in 3-D at worst);
    // the tables add < 0.03 mm.
    EXPECT_LE(e.fixed_mm, 1.0) << "res " << res;
    EXPECT_LE(e.float_mm, 0.1) << "res " << res;
    std::printf("res %.4f m: %zu points, max |fixed - float64| = %.3f mm, float32 %.4f mm\n", res,
                e.n, e.fixed_mm, e.float_mm);
  }
}

TEST(Fixed, ConversionWithHorizontalOffsetsAndLensHeight) {
  Calibration cal = factory_rs16(0.0025);
  for (int c = 0; c < 16; ++c) cal.horizontal_deg[c] = (c % 2 ? 4.05 : -3.97);  // Helios-like
  cal.rz_m = 0.0635;
  const ErrorStats e = sweep(cal, 180.0, 1999);
  EXPECT_LE(e.fixed_mm, 1.0);
  EXPECT_LE(e.float_mm, 0.1);
}

TEST(Fixed, WidthsFitTheDsp) {
  using namespace fixed;
  // stage-1 product -> r_xy: the largest raw with the coarsest unit (1 cm) must fit s25
  const int64_t cw_max = std::llround(10.0 * (1 << kChanFrac));
  EXPECT_LT(cw_max, int64_t{1} << 24);
  EXPECT_LT(round_shift(65535 * cw_max, kChanFrac - kRayFrac), int64_t{1} << 24);
  EXPECT_LT(int64_t{1} << kTrigFrac, int64_t{1} << 24);  // cos = 1.0 fits s24+1
  EXPECT_LE(int64_t{1} << kRotFrac, (int64_t{1} << 24) - 1);
  EXPECT_EQ(kDiffMax, 131071);
  EXPECT_LT(3ULL * kDiffMax * kDiffMax, 1ULL << 36);
}

TEST(Fixed, SaturatedDifferencesKeepTheNearestNeighbour) {
  using namespace fixed;
  EXPECT_EQ(sat_diff(200000, 0), kDiffMax);
  EXPECT_EQ(sat_diff(-200000, 0), kDiffMin);
  EXPECT_EQ(sat_diff(INT32_MAX, INT32_MIN), kDiffMax);
  EXPECT_EQ(sat_diff(5, 7), -2);
  std::mt19937 rng(42);
  std::uniform_int_distribution<int32_t> far(-2000000, 2000000), near(-75000, 75000);
  for (int trial = 0; trial < 20000; ++trial) {
    const Xyz32 q{far(rng), far(rng), far(rng)};
    // a candidate within 130 m (|d| < 75 m per axis) and one anywhere
    const Xyz32 a{q.x + near(rng), q.y + near(rng), q.z + near(rng)};
    const Xyz32 b{far(rng), far(rng), far(rng)};
    auto exact = [&](Xyz32 p) {
      const double dx = double(q.x) - p.x, dy = double(q.y) - p.y, dz = double(q.z) - p.z;
      return dx * dx + dy * dy + dz * dz;
    };
    if (std::sqrt(exact(a)) >= kDiffMax) continue;
    // the unsaturated squared distance is exact
    EXPECT_EQ(double(sq_dist_mm2(q, a)), exact(a));
    if (exact(b) > exact(a)) EXPECT_GE(sq_dist_mm2(q, b), sq_dist_mm2(q, a));
  }
}

TEST(Fixed, PoseTransformMatchesDouble) {
  using namespace fixed;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ang(-M_PI, M_PI), pos(-200000, 200000), tr(-1e6, 1e6);
  double worst = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const double a = ang(rng), b = ang(rng) / 4, c = ang(rng) / 4;
    // R = Rz(a) Ry(b) Rx(c)
    const double ca = std::cos(a), sa = std::sin(a), cb = std::cos(b), sb = std::sin(b),
                 cc = std::cos(c), sc = std::sin(c);
    const double R[9] = {ca * cb,
                         ca * sb * sc - sa * cc,
                         ca * sb * cc + sa * sc,
                         sa * cb,
                         sa * sb * sc + ca * cc,
                         sa * sb * cc - ca * sc,
                         -sb,
                         cb * sc,
                         cb * cc};
    const double t[3] = {tr(rng), tr(rng), tr(rng) / 100};
    PoseQ T{};
    for (int i = 0; i < 9; ++i) T.r[i] = static_cast<int32_t>(std::llround(R[i] * (1 << kRotFrac)));
    for (int i = 0; i < 3; ++i)
      T.t[i] = static_cast<int32_t>(std::llround(t[i] * (1 << kTransFrac)));
    const Xyz32 p{static_cast<int32_t>(pos(rng)), static_cast<int32_t>(pos(rng)),
                  static_cast<int32_t>(pos(rng) / 10)};
    const Xyz32 o = transform(T, p);
    const double ref[3] = {R[0] * p.x + R[1] * p.y + R[2] * p.z + t[0],
                           R[3] * p.x + R[4] * p.y + R[5] * p.z + t[1],
                           R[6] * p.x + R[7] * p.y + R[8] * p.z + t[2]};
    worst =
        std::max({worst, std::abs(o.x - ref[0]), std::abs(o.y - ref[1]), std::abs(o.z - ref[2])});
  }
  EXPECT_LE(worst, 0.6);  // output rounding 0.5 mm plus < 0.1 mm from R and t
}
