// Simulator tests. Packet facts are checked against the spec's byte offsets written out here
// (shared/specs/robosense_protocols.md), not through the simulator's own helpers.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <tuple>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/sim/rs16_sim.hpp"
#include "lidarnn/sim/scene.hpp"
#include "lidarnn/sim/trajectory.hpp"

namespace {

using lidarnn::PcapRecord;
using namespace lidarnn::sim;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

unsigned be16(const std::vector<uint8_t>& p, size_t off) { return (p[off] << 8) | p[off + 1]; }

bool starts_with(const std::vector<uint8_t>& p, std::vector<uint8_t> magic) {
  return p.size() >= magic.size() && std::equal(magic.begin(), magic.end(), p.begin());
}
bool is_msop(const PcapRecord& r) {
  return starts_with(r.payload, {0x55, 0xAA, 0x05, 0x0A, 0x5A, 0xA5, 0x50, 0xA0});
}
bool is_difop(const PcapRecord& r) {
  return starts_with(r.payload, {0xA5, 0xFF, 0x00, 0x5A, 0x11, 0x11, 0x55, 0x55});
}
std::vector<const PcapRecord*> msops(const SimOutput& out) {
  std::vector<const PcapRecord*> v;
  for (const auto& r : out.records)
    if (is_msop(r)) v.push_back(&r);
  return v;
}
// Block azimuths in stream order (spec §2.3: BE u16 at 42 + 100 b + 2).
std::vector<unsigned> block_azimuths(const SimOutput& out) {
  std::vector<unsigned> az;
  for (const auto* r : msops(out))
    for (int b = 0; b < 12; ++b) az.push_back(be16(r->payload, 42 + 100 * b + 2));
  return az;
}
int wraps(const std::vector<unsigned>& az) {
  int n = 0;
  for (size_t i = 1; i < az.size(); ++i) n += az[i] < az[i - 1];
  return n;
}
double yaw_of(const Eigen::Isometry3d& T) { return std::atan2(T.linear()(1, 0), T.linear()(0, 0)); }

const SimOutput& default_single() {
  static const SimOutput out = simulate_rs16(Rs16SimOptions{});
  return out;
}
const SimOutput& default_dual() {
  static const SimOutput out = [] {
    Rs16SimOptions o;
    o.dual = true;
    o.frames = 3;
    return simulate_rs16(o);
  }();
  return out;
}

// ---------------------------------------------------------------- scene

TEST(SimScene, GroundRangeFromHeightAndAngle) {
  Scene s;
  s.add(Ground{}, 40);
  for (double elev_deg : {-1.0, -5.0, -15.0, -45.0}) {
    const double e = elev_deg * kDeg, yaw = 0.3;
    const Eigen::Vector3d d(std::cos(e) * std::cos(yaw), std::cos(e) * std::sin(yaw), std::sin(e));
    const Hit h = s.raycast({1, 2, 1.8}, d, 200);
    ASSERT_EQ(h.count, 1) << elev_deg;
    EXPECT_NEAR(h.first.range_m, 1.8 / std::sin(-e), 1e-9);
    EXPECT_EQ(h.first.intensity, 40);
  }
  EXPECT_EQ(s.raycast({0, 0, 1.8}, {0, 0, 1}, 200).count, 0);  // up: nothing
  EXPECT_EQ(s.raycast({0, 0, 1.8}, {1, 0, 0}, 200).count, 0);  // parallel
  const double e = -1.0 * kDeg;  // 103 m away: beyond a 100 m max range
  EXPECT_EQ(s.raycast({0, 0, 1.8}, {std::cos(e), 0, std::sin(e)}, 100).count, 0);
}

TEST(SimScene, BoxFaces) {
  Scene s;
  s.add(Box{{10, -1, 0}, {12, 1, 3}}, 77);
  Hit h = s.raycast({0, 0, 1}, {1, 0, 0}, 200);
  ASSERT_EQ(h.count, 1);
  EXPECT_NEAR(h.first.range_m, 10.0, 1e-12);
  EXPECT_EQ(h.first.intensity, 77);
  EXPECT_EQ(h.first.primitive, 0);
  // Diagonal onto the y = -1 face from the side.
  const Eigen::Vector3d d = Eigen::Vector3d(1, 1, 0).normalized();
  h = s.raycast({10, -2, 1}, d, 200);
  ASSERT_EQ(h.count, 1);
  EXPECT_NEAR(h.first.range_m, std::sqrt(2.0), 1e-12);
  // Top face from above; a ray past the box misses.
  EXPECT_NEAR(s.raycast({11, 0, 5}, {0, 0, -1}, 200).first.range_m, 2.0, 1e-12);
  EXPECT_EQ(s.raycast({0, 0, 3.5}, {1, 0, 0}, 200).count, 0);
}

TEST(SimScene, PoleSideAndTopCap) {
  Scene s;
  s.add(Cylinder{5, 0, 0.2, 0, 6}, 180);
  Hit h = s.raycast({0, 0, 1}, {1, 0, 0}, 200);
  ASSERT_EQ(h.count, 1);
  EXPECT_NEAR(h.first.range_m, 4.8, 1e-12);
  EXPECT_EQ(h.first.intensity, 180);
  // Tangent offset: chord geometry, y = 0.1 -> x = 5 - sqrt(0.04 - 0.01).
  h = s.raycast({0, 0.1, 1}, {1, 0, 0}, 200);
  EXPECT_NEAR(h.first.range_m, 5 - std::sqrt(0.03), 1e-12);
  EXPECT_EQ(s.raycast({0, 0.25, 1}, {1, 0, 0}, 200).count, 0);
  EXPECT_EQ(s.raycast({0, 0, 6.5}, {1, 0, 0}, 200).count, 0);  // above the pole
  EXPECT_NEAR(s.raycast({5.1, 0, 10}, {0, 0, -1}, 200).first.range_m, 4.0, 1e-12);  // cap
}

TEST(SimScene, WallAtAnyYaw) {
  Scene s;
  s.add(Wall{{0, 5}, {10, -5}, 0, 3}, 90);  // 45 deg diagonal through (5, 0)
  Hit h = s.raycast({0, 0, 1}, {1, 0, 0}, 200);
  ASSERT_EQ(h.count, 1);
  EXPECT_NEAR(h.first.range_m, 5.0, 1e-12);
  h = s.raycast({10, 10, 1}, Eigen::Vector3d(-1, -1, 0).normalized(), 200);  // other side
  EXPECT_NEAR(h.first.range_m, 15 / std::sqrt(2.0), 1e-12);    // meets it at (2.5, 2.5)
  EXPECT_EQ(s.raycast({0, 0, 3.5}, {1, 0, 0}, 200).count, 0);  // over the top
  EXPECT_EQ(s.raycast({0, -6, 1}, {1, 0, 0}, 200).count, 0);   // line at x = 11: past the end
}

TEST(SimScene, TranslucentGivesSecondReturn) {
  Scene s;
  s.add(Wall{{3, -5}, {3, 5}, 0, 2}, 12, true);
  s.add(Box{{10, -5, 0}, {11, 5, 5}}, 150);
  Hit h = s.raycast({0, 0, 1}, {1, 0, 0}, 200);
  ASSERT_EQ(h.count, 2);
  EXPECT_NEAR(h.first.range_m, 3.0, 1e-12);
  EXPECT_EQ(h.first.intensity, 12);
  EXPECT_NEAR(h.second.range_m, 10.0, 1e-12);
  EXPECT_EQ(h.second.intensity, 150);
  // Above the fence: the box only, one return. Behind it nothing within range: one return.
  h = s.raycast({0, 0, 3}, {1, 0, 0}, 200);
  ASSERT_EQ(h.count, 1);
  EXPECT_NEAR(h.first.range_m, 10.0, 1e-12);
  h = s.raycast({0, 0, 1}, {1, 0, 0}, 8);
  ASSERT_EQ(h.count, 1);
  EXPECT_NEAR(h.first.range_m, 3.0, 1e-12);
  // An opaque first hit never reports a second one.
  h = s.raycast({12, 0, 1}, {-1, 0, 0}, 200);
  ASSERT_EQ(h.count, 1);
  EXPECT_NEAR(h.first.range_m, 1.0, 1e-12);
}

TEST(SimScene, BuiltInScenesAreSeededAndBounded) {
  const Scene a = Scene::make("street", 7), b = Scene::make("street", 7),
              c = Scene::make("street", 8);
  ASSERT_EQ(a.primitives().size(), b.primitives().size());
  int differing = 0;
  for (double yaw = 0; yaw < 360; yaw += 1.0) {
    const Eigen::Vector3d d(std::cos(yaw * kDeg), std::sin(yaw * kDeg), -0.02);
    const Hit ha = a.raycast({0, 0, 1.8}, d, 200), hb = b.raycast({0, 0, 1.8}, d, 200),
              hc = c.raycast({0, 0, 1.8}, d, 200);
    EXPECT_EQ(ha.first.range_m, hb.first.range_m);
    differing += ha.first.range_m != hc.first.range_m;
  }
  EXPECT_GT(differing, 10);
  // Street fence at y = 8.5 (x in [-10, 35]) in front of buildings at y >= 10: looking left from
  // the pavement edge, the fence first and mostly a building behind it.
  int fence = 0, behind = 0;
  for (double x = -9.5; x < 35; x += 0.5) {
    const Hit h = a.raycast({x, 6, 1.0}, {0, 1, 0}, 200);
    ASSERT_GE(h.count, 1);
    if (h.first.range_m < 2.5 - 1e-9) continue;  // a pole at y = 7.5 in front
    ++fence;
    EXPECT_NEAR(h.first.range_m, 2.5, 1e-9);
    EXPECT_EQ(h.first.intensity, 12);
    if (h.count == 2) {
      ++behind;
      EXPECT_GE(h.second.range_m, 4.0);
    }
  }
  EXPECT_GT(fence, 80);
  EXPECT_GT(behind, 45);
  // Room: every horizontal ray from the centre ends on a wall within 10 m.
  const Scene room = Scene::make("room", 3);
  for (double yaw = 0; yaw < 360; yaw += 2.0) {
    const Hit hr = room.raycast({0, 0, 1.8}, {std::cos(yaw * kDeg), std::sin(yaw * kDeg), 0}, 200);
    ASSERT_GE(hr.count, 1);
    EXPECT_LE(hr.first.range_m, 10.0);
  }
  EXPECT_NEAR(room.raycast({0, 0, 1.8}, {0, 0, 1}, 200).first.range_m, 1.2, 1e-9);  // ceiling
  EXPECT_THROW(Scene::make("moon", 1), lidarnn::Error);
}

// ---------------------------------------------------------------- trajectory

TEST(SimTrajectory, SpeedYawRateAndContinuity) {
  Trajectory t;
  t.speed_mps = 5;
  t.yaw_rate_dps = 0;
  EXPECT_TRUE(t.T_world_sensor(2.0).translation().isApprox(Eigen::Vector3d(10, 0, 1.8), 1e-12));
  t.yaw_rate_dps = 36;  // a 10 s circle of circumference 50 m
  const double radius_m = 50 / (2 * kPi);
  const Eigen::Isometry3d half = t.T_world_sensor(5.0);
  EXPECT_NEAR(half.translation().x(), 0, 1e-9);
  EXPECT_NEAR(half.translation().y(), 2 * radius_m, 1e-9);
  EXPECT_NEAR(std::abs(yaw_of(half)), kPi, 1e-9);
  EXPECT_NEAR(yaw_of(t.T_world_sensor(1.0)), 36 * kDeg, 1e-12);
  // Continuous: 1 us apart is 5 um and 36 udeg apart, also through the small-angle branch.
  for (double ts : {0.0, 1e-9, 0.3, 7.1}) {
    const Eigen::Isometry3d a = t.T_world_sensor(ts), b = t.T_world_sensor(ts + 1e-6);
    EXPECT_NEAR((b.translation() - a.translation()).norm(), 5e-6, 1e-10);
  }
  Trajectory tiny = t;
  tiny.yaw_rate_dps = 1e-9;
  t.yaw_rate_dps = 0;
  EXPECT_LT((tiny.T_world_sensor(3).translation() - t.T_world_sensor(3).translation()).norm(),
            1e-9);
  // Wobble tilts the sensor but leaves the position alone.
  Trajectory w = t;
  w.wobble_pitch_deg = 1;
  w.wobble_roll_deg = 1;
  const Eigen::Isometry3d tw = w.T_world_sensor(0.4);
  EXPECT_TRUE(tw.translation().isApprox(t.T_world_sensor(0.4).translation(), 1e-12));
  const double tilt = std::acos(tw.linear()(2, 2));
  EXPECT_GT(tilt, 0.1 * kDeg);
  EXPECT_LT(tilt, 1.5 * kDeg);
}

// ---------------------------------------------------------------- RS-16 packets

TEST(SimRs16, MsopLayout) {
  const SimOutput& out = default_single();
  const auto m = msops(out);
  ASSERT_GT(m.size(), 700u);
  for (const auto* r : m) {
    ASSERT_EQ(r->payload.size(), 1248u);
    EXPECT_EQ(r->src_port, 6699);
    EXPECT_EQ(r->dst_port, 6699);
    EXPECT_EQ(r->payload[30], 0x01);
    EXPECT_EQ(r->payload[1246], 0x00);
    EXPECT_EQ(r->payload[1247], 0xFF);
    for (int b = 0; b < 12; ++b) {
      EXPECT_EQ(r->payload[42 + 100 * b], 0xFF);
      EXPECT_EQ(r->payload[43 + 100 * b], 0xEE);
    }
    for (int i = 1242; i < 1246; ++i) EXPECT_EQ(r->payload[i], 0);
    // Temperature 35.5 C: v = 568 -> b38 = (568 mod 32) << 3 = 0xC0, b39 = 568 div 32 = 0x11.
    EXPECT_EQ(r->payload[38], 0xC0);
    EXPECT_EQ(r->payload[39], 0x11);
  }
  // 1700000000 s = 2023-11-14 22:13:20 UTC; the second packet is 1.332 ms later.
  const std::vector<uint8_t> ymd0 = {23, 11, 14, 22, 13, 20, 0, 0, 0, 0};
  const std::vector<uint8_t> ymd1 = {23, 11, 14, 22, 13, 20, 0, 1, 1, 76};  // 1 ms, 332 us
  EXPECT_EQ(std::vector<uint8_t>(m[0]->payload.begin() + 20, m[0]->payload.begin() + 30), ymd0);
  EXPECT_EQ(std::vector<uint8_t>(m[1]->payload.begin() + 20, m[1]->payload.begin() + 30), ymd1);
}

TEST(SimRs16, DifopFields) {
  const SimOutput& out = default_single();
  ASSERT_TRUE(is_difop(out.records.front()));  // sent before the first MSOP
  const Rs16SimOptions opt;
  int n = 0;
  for (const auto& r : out.records) {
    if (!is_difop(r)) continue;
    ++n;
    const auto& p = r.payload;
    ASSERT_EQ(p.size(), 1248u);
    EXPECT_EQ(r.src_port, 7788);
    EXPECT_EQ(r.dst_port, 7788);
    EXPECT_EQ(be16(p, 8), 600u);
    EXPECT_EQ(std::vector<uint8_t>(p.begin() + 10, p.begin() + 18),
              (std::vector<uint8_t>{192, 168, 1, 200, 192, 168, 1, 102}));
    EXPECT_EQ(be16(p, 24), 6699u);
    EXPECT_EQ(be16(p, 26), 6699u);
    EXPECT_EQ(be16(p, 28), 7788u);
    EXPECT_EQ(be16(p, 30), 7788u);
    EXPECT_EQ(be16(p, 32), 0u);
    EXPECT_EQ(be16(p, 34), 36000u);
    // TOP_FRM 41-43 must not be a 1 cm pattern; BOT_FRM 45-47 >= 08 02 09.
    const std::vector<uint8_t> top(p.begin() + 41, p.begin() + 44);
    for (const auto& pat : std::vector<std::vector<uint8_t>>{
             {0, 0, 0}, {0xFF, 0xFF, 0xFF}, {0x55, 0xAA, 0x5A}, {0xE9, 0x01, 0x00}})
      EXPECT_NE(top, pat);
    EXPECT_GE(std::vector<uint8_t>(p.begin() + 45, p.begin() + 48),
              (std::vector<uint8_t>{0x08, 0x02, 0x09}));
    EXPECT_EQ(p[291], 0xC1);
    EXPECT_EQ(p[300], 0x01);
    EXPECT_EQ(p[303], 23);  // year of the UTC time field
    for (int c = 0; c < 16; ++c) {
      const int v = (p[1165 + 3 * c] << 16) | (p[1166 + 3 * c] << 8) | p[1167 + 3 * c];
      const double w = (c < 8 ? -1 : 1) * v / 10000.0;
      EXPECT_NEAR(w, opt.vertical_deg[c], 1e-4 + 1e-12) << c;
    }
    EXPECT_EQ(p[1246], 0x0F);
    EXPECT_EQ(p[1247], 0xF0);
  }
  EXPECT_EQ(n, 1);  // 1 s period, the last MSOP is at 0.999 s
  EXPECT_EQ(be16(out.records.front().payload, 1165), 0x0249u);  // 149994 = 0x0249EA
  EXPECT_EQ(out.records.front().payload[1167], 0xEA);
}

TEST(SimRs16, DifopPeriodAndOrder) {
  Rs16SimOptions o;
  o.frames = 10;
  o.difop_period_s = 0.25;
  o.scene = "room";
  o.speed_mps = 1;
  SimOutput out = simulate_rs16(o);
  std::vector<int64_t> difop_ns;
  for (size_t i = 0; i < out.records.size(); ++i) {
    if (i > 0) {
      EXPECT_LE(out.records[i - 1].stamp_ns, out.records[i].stamp_ns);
    }
    if (is_difop(out.records[i])) difop_ns.push_back(out.records[i].stamp_ns - o.start_ns);
  }
  EXPECT_EQ(difop_ns, (std::vector<int64_t>{0, 250000000, 500000000, 750000000}));
  o.difop_first = false;
  out = simulate_rs16(o);
  EXPECT_TRUE(is_msop(out.records.front()));
  int n = 0;
  for (const auto& r : out.records) n += is_difop(r);
  EXPECT_EQ(n, 3);
}

TEST(SimRs16, SingleBlockAzimuthsAndPacketRate) {
  const SimOutput& out = default_single();
  const auto az = block_azimuths(out);
  EXPECT_EQ(az.front(), 0u);
  for (size_t i = 1; i < az.size(); ++i) {
    const unsigned d = (az[i] + 36000 - az[i - 1]) % 36000;
    EXPECT_GE(d, 39u);  // 39.96 per block at 600 rpm
    EXPECT_LE(d, 41u);
  }
  const auto m = msops(out);
  for (size_t i = 1; i < m.size(); ++i) EXPECT_EQ(m[i]->stamp_ns - m[i - 1]->stamp_ns, 1332000);
  const double rate = (m.size() - 1) / ((m.back()->stamp_ns - m.front()->stamp_ns) * 1e-9);
  EXPECT_NEAR(rate, 1 / 1.332e-3, 1e-9);  // 750.75 pkt/s
  EXPECT_NEAR(rate, 750.75, 0.001);
}

TEST(SimRs16, DualBlocksReturnsAndRate) {
  const SimOutput& out = default_dual();
  ASSERT_TRUE(is_difop(out.records.front()));
  EXPECT_EQ(out.records.front().payload[300], 0x00);
  const auto az = block_azimuths(out);
  for (size_t i = 1; i < az.size(); ++i) {
    const unsigned d = (az[i] + 36000 - az[i - 1]) % 36000;
    EXPECT_GE(d, 19u);  // 19.98 per firing
    EXPECT_LE(d, 21u);
  }
  const auto m = msops(out);
  for (size_t i = 1; i < m.size(); ++i) EXPECT_EQ(m[i]->stamp_ns - m[i - 1]->stamp_ns, 666000);
  EXPECT_NEAR((m.size() - 1) / ((m.back()->stamp_ns - m.front()->stamp_ns) * 1e-9), 1501.5, 0.002);
  EXPECT_EQ(wraps(az), 3);
  // The translucent fence: some slots carry a near first and a farther second return.
  int two_echo = 0, same = 0;
  for (const auto* r : m)
    for (int b = 0; b < 12; ++b)
      for (int c = 0; c < 16; ++c) {
        const unsigned r1 = be16(r->payload, 42 + 100 * b + 4 + 3 * c);
        const unsigned r2 = be16(r->payload, 42 + 100 * b + 4 + 3 * (c + 16));
        if (r1 && r2 && r2 > r1) ++two_echo;
        if (r1 && r1 == r2) ++same;
        EXPECT_FALSE(r1 && r2 && r2 < r1);
      }
  EXPECT_GT(two_echo, 100);
  EXPECT_GT(same, two_echo);  // a single echo fills both halves
}

TEST(SimRs16, FrameCountAndFramePoses) {
  const SimOutput& out = default_single();
  EXPECT_EQ(wraps(block_azimuths(out)), 10);  // starts at 0 deg: 10 wraps close 10 frames
  ASSERT_EQ(out.poses.size(), 11u);
  for (size_t i = 0; i < out.poses.size(); ++i)
    EXPECT_EQ(out.poses[i].first, Rs16SimOptions{}.start_ns + int64_t(i) * 100000000);
  // The last MSOP carries the block that starts frame 11 and nothing much after it.
  const auto m = msops(out);
  EXPECT_LE(m.back()->stamp_ns, out.poses.back().first);
  EXPECT_GT(m.back()->stamp_ns + 1332000, out.poses.back().first);

  Rs16SimOptions o;
  o.frames = 3;
  o.start_azimuth_deg = 90;
  o.rpm = 1200;
  const SimOutput q = simulate_rs16(o);
  const auto az = block_azimuths(q);
  EXPECT_EQ(az.front(), 9000u);
  EXPECT_EQ(wraps(az), 4);  // the first crossing, then three complete revolutions
  ASSERT_EQ(q.poses.size(), 4u);
  EXPECT_EQ(q.poses[0].first - o.start_ns, 37500000);  // 270 deg at 20 rev/s
  EXPECT_EQ(q.poses[1].first - q.poses[0].first, 50000000);
}

// Decodes every slot with the spec's rules written out here and compares with the ground truth.
void expect_points_decode(const SimOutput& out, bool dual, double res_m, double tol_m) {
  const Rs16SimOptions defaults;
  std::vector<double> vert(16);
  ASSERT_TRUE(is_difop(out.records.front()));
  for (int c = 0; c < 16; ++c) {
    const auto& p = out.records.front().payload;
    vert[c] = (c < 8 ? -1 : 1) *
              ((p[1165 + 3 * c] << 16) | (p[1166 + 3 * c] << 8) | p[1167 + 3 * c]) / 10000.0;
  }
  const double D = std::round(36000 * (600 / 60) * 55.5e-6);  // 20 at 600 rpm
  std::map<std::tuple<int64_t, int, int>, const SimPoint*> truth;
  for (const auto& pt : out.points) truth[{pt.packet, pt.block, pt.slot}] = &pt;
  EXPECT_EQ(truth.size(), out.points.size());
  size_t decoded = 0;
  double worst_m = 0;
  for (size_t i = 0; i < out.records.size(); ++i) {
    const auto& rec = out.records[i];
    if (!is_msop(rec)) continue;
    const auto& p = rec.payload;
    for (int b = 0; b < 12; ++b) {
      const int A = be16(p, 42 + 100 * b + 2);
      double delta = dual ? D : 2 * D;
      if (b < 11) {
        int d = be16(p, 42 + 100 * (b + 1) + 2) - A;
        if (d < 0) d += 36000;
        if (d <= 100) delta = d;
      }
      for (int s = 0; s < 32; ++s) {
        const unsigned raw = be16(p, 42 + 100 * b + 4 + 3 * s);
        const auto it = truth.find({int64_t(i), b, s});
        if (raw == 0) {
          EXPECT_TRUE(it == truth.end());
          continue;
        }
        ASSERT_TRUE(it != truth.end()) << "packet " << i << " block " << b << " slot " << s;
        const SimPoint& pt = *it->second;
        ++decoded;
        const int c = s % 16;
        const double frac = dual ? 2.8 * c / 55.5 : (55.5 * (s / 16) + 2.8 * c) / 111.0;
        const int alpha = (A + static_cast<int>(std::trunc(delta * frac))) % 36000;
        const int64_t t_ns =
            rec.stamp_ns + (dual ? b * 55500 : b * 111000 + (s / 16) * 55500) + c * 2800;
        EXPECT_EQ(pt.azimuth_cdeg, alpha);
        EXPECT_EQ(pt.stamp_ns, t_ns);
        EXPECT_EQ(pt.channel, c);
        EXPECT_EQ(pt.ret, dual ? s / 16 : 0);
        EXPECT_EQ(pt.raw, raw);
        EXPECT_EQ(pt.intensity, p[42 + 100 * b + 6 + 3 * s]);
        const double r = raw * res_m, w = vert[c] * kDeg, a = alpha / 100.0 * kDeg;
        const double x = r * std::cos(w) * std::cos(a) + defaults.rx_m * std::cos(a);
        const double y = -r * std::cos(w) * std::sin(a) - defaults.rx_m * std::sin(a);
        const double z = r * std::sin(w);
        const double err = std::sqrt(std::pow(x - pt.xyz_m[0], 2) + std::pow(y - pt.xyz_m[1], 2) +
                                     std::pow(z - pt.xyz_m[2], 2));
        worst_m = std::max(worst_m, err);
        EXPECT_NEAR(std::abs(pt.range_m - r), 0, tol_m);
      }
    }
  }
  EXPECT_EQ(decoded, out.points.size());
  EXPECT_LE(worst_m, tol_m);
}

TEST(SimRs16, PointsDecodeBackWithinQuantumSingle) {
  const SimOutput& out = default_single();
  EXPECT_GT(out.points.size(), 10 * 20000u);
  expect_points_decode(out, false, 0.005, 0.0025 + 1e-9);
}

TEST(SimRs16, PointsDecodeBackWithinQuantumDual) {
  expect_points_decode(default_dual(), true, 0.005, 0.0025 + 1e-9);
}

TEST(SimRs16, RangeGateAndOneCentimetre) {
  Rs16SimOptions o;
  o.frames = 1;
  o.scene = "room";
  o.speed_mps = 0;
  o.distance_resolution_m = 0.01;
  o.min_range_m = 2.0;
  o.max_range_m = 6.0;
  const SimOutput out = simulate_rs16(o);
  const auto& difop = out.records.front().payload;
  EXPECT_EQ(std::vector<uint8_t>(difop.begin() + 41, difop.begin() + 44),
            (std::vector<uint8_t>{0x55, 0xAA, 0x5A}));  // ros_rslidar reads this as 1 cm
  ASSERT_FALSE(out.points.empty());
  for (const auto& pt : out.points) {
    EXPECT_GE(pt.raw, 200);
    EXPECT_LE(pt.raw, 600);
    EXPECT_NEAR(pt.raw * 0.01, pt.range_m, 0.005 + 1e-9);
  }
  expect_points_decode(out, false, 0.01, 0.005 + 1e-9);
}

TEST(SimRs16, GroundTruthLiesOnTheGround) {
  // Level sensor 1.8 m up, no yaw: world z = sensor z + 1.8; the lowest laser mostly sees ground.
  const SimOutput& out = default_single();
  int c0 = 0, on_ground = 0;
  for (const auto& pt : out.points) {
    if (pt.channel != 0) continue;
    ++c0;
    on_ground += std::abs(pt.xyz_m[2] + 1.8) < 1e-9;
  }
  EXPECT_GT(on_ground, c0 * 6 / 10);
}

TEST(SimRs16, DeterministicForASeed) {
  Rs16SimOptions o;
  o.frames = 2;
  o.noise_m = 0.02;
  const SimOutput a = simulate_rs16(o), b = simulate_rs16(o);
  ASSERT_EQ(a.records.size(), b.records.size());
  for (size_t i = 0; i < a.records.size(); ++i) {
    EXPECT_EQ(a.records[i].payload, b.records[i].payload);
    EXPECT_EQ(a.records[i].stamp_ns, b.records[i].stamp_ns);
  }
  EXPECT_EQ(a.points.size(), b.points.size());
  o.seed = 2;
  const SimOutput c = simulate_rs16(o);
  ASSERT_EQ(a.records.size(), c.records.size());
  int differ = 0;
  for (size_t i = 0; i < a.records.size(); ++i)
    differ += a.records[i].payload != c.records[i].payload;
  EXPECT_GT(differ, int(a.records.size()) / 2);
  // Noise: raw distances spread around the true range with about the requested sigma.
  double sum2 = 0;
  for (const auto& pt : a.points) sum2 += std::pow(pt.raw * 0.005 - pt.range_m, 2);
  const double sigma = std::sqrt(sum2 / a.points.size());
  EXPECT_NEAR(sigma, std::sqrt(0.02 * 0.02 + 0.005 * 0.005 / 12), 0.002);
}

TEST(SimRs16, PoseSpeedAndYawRate) {
  Rs16SimOptions o;
  o.frames = 5;
  o.speed_mps = 8;
  o.yaw_rate_dps = 30;
  o.pose_every_packet = true;
  o.scene = "room";
  const SimOutput out = simulate_rs16(o);
  ASSERT_GT(out.poses.size(), 300u);
  for (size_t i = 1; i < out.poses.size(); ++i) {
    const double dt = (out.poses[i].first - out.poses[i - 1].first) * 1e-9;
    ASSERT_GT(dt, 0);
    const auto& A = out.poses[i - 1].second;
    const auto& B = out.poses[i].second;
    EXPECT_NEAR((B.translation() - A.translation()).norm(), 8 * dt, 1e-6);
    EXPECT_NEAR(yaw_of(B) - yaw_of(A), 30 * kDeg * dt, 1e-9);
    EXPECT_NEAR(B.translation().z(), 1.8, 1e-12);
  }
  // Frame starts are among them, 0.1 s apart.
  int frame_starts = 0;
  for (const auto& [t, T] : out.poses) frame_starts += (t - o.start_ns) % 100000000 == 0;
  EXPECT_EQ(frame_starts, 6);
}

TEST(SimRs16, WriteTum) {
  const std::string path = ::testing::TempDir() + "lidarnn_sim_tum.txt";
  const SimOutput& out = default_single();
  write_tum(path, out.poses);
  std::ifstream in(path);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(in, line)) lines.push_back(line);
  ASSERT_EQ(lines.size(), out.poses.size());
  EXPECT_EQ(lines[0],
            "1700000000.000000000 0.000000000 0.000000000 1.800000000 0.000000000 0.000000000 "
            "0.000000000 1.000000000");
  EXPECT_EQ(lines[1].substr(0, 33), "1700000000.100000000 0.500000000 ");
  std::remove(path.c_str());
  EXPECT_THROW(write_tum("/nonexistent-dir/x.txt", out.poses), lidarnn::Error);
}

TEST(SimRs16, RejectsInconsistentOptions) {
  Rs16SimOptions o;
  o.vertical_deg[3] = 2.0;  // c0-c7 must point down: the DIFOP cannot carry the sign
  EXPECT_THROW(simulate_rs16(o), lidarnn::Error);
  o = Rs16SimOptions{};
  o.vertical_deg.pop_back();
  EXPECT_THROW(simulate_rs16(o), lidarnn::Error);
  o = Rs16SimOptions{};
  o.rpm = 5000;
  EXPECT_THROW(simulate_rs16(o), lidarnn::Error);
  o = Rs16SimOptions{};
  o.frames = 0;
  EXPECT_THROW(simulate_rs16(o), lidarnn::Error);
  o = Rs16SimOptions{};
  o.scene = "moon";
  EXPECT_THROW(simulate_rs16(o), lidarnn::Error);
}

}  // namespace
