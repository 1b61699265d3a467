// Generic spinning-LiDAR simulator: beam tables, firing times, the skew of a moving sensor's
// cloud, point orders, determinism. References are computed here from the documented model
// (spinning_sim.hpp), not through the simulator's helpers.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <utility>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/sim/spinning_sim.hpp"

namespace {

using namespace lidarnn::sim;

constexpr double kPi = 3.14159265358979323846;

SpinningSimOptions small(const std::string& beams, int frames = 2) {
  SpinningSimOptions o;
  o.beams = beams;
  o.frames = frames;
  o.threads = 2;
  return o;
}

Eigen::Vector3d world_point(const SpinningSimOptions& o, const SpinningFrame& f, size_t i) {
  const Trajectory traj = spinning_trajectory(o);
  const Eigen::Isometry3d T =
      traj.T_world_sensor(static_cast<double>(f.stamp_ns[i] - o.start_ns) * 1e-9);
  return T * Eigen::Vector3d(f.xyz_m[3 * i], f.xyz_m[3 * i + 1], f.xyz_m[3 * i + 2]);
}

TEST(SimSpinning, PresetTables) {
  struct Want {
    const char* name;
    size_t lasers;
    int columns;
    double lo_deg, hi_deg;
  };
  for (const Want& w :
       {Want{"vlp16", 16, 1800, -15, 15}, Want{"hdl32", 32, 2170, -30.67, 10.67},
        Want{"hdl64", 64, 2000, -24.9, 2.0}, Want{"os128", 128, 2048, -22.5, 22.5}}) {
    SCOPED_TRACE(w.name);
    const SpinningBeams b = spinning_beams(small(w.name));
    ASSERT_EQ(b.vertical_deg.size(), w.lasers);
    EXPECT_EQ(b.columns, w.columns);
    const auto [lo, hi] = std::minmax_element(b.vertical_deg.begin(), b.vertical_deg.end());
    EXPECT_NEAR(*lo, w.lo_deg, 1e-9);
    EXPECT_NEAR(*hi, w.hi_deg, 1e-9);
    // ring = elevation rank: a permutation, ascending with the elevation
    std::set<int> rings(b.ring.begin(), b.ring.end());
    EXPECT_EQ(rings.size(), w.lasers);
    EXPECT_EQ(*rings.rbegin(), static_cast<int>(w.lasers) - 1);
    for (size_t a = 0; a < w.lasers; ++a)
      for (size_t c = 0; c < w.lasers; ++c)
        if (b.vertical_deg[a] < b.vertical_deg[c]) EXPECT_LT(b.ring[a], b.ring[c]);
  }
  // VLP-16 laser order (manual): -15, +1, -13, ... 2.304 us apart.
  const SpinningBeams v = spinning_beams(small("vlp16"));
  EXPECT_EQ(v.vertical_deg[0], -15);
  EXPECT_EQ(v.vertical_deg[1], 1);
  EXPECT_EQ(v.firing_offset_ns[15], 15 * 2304);
  // HDL-64E: upper block ids 0-31 (+2 .. -8.33), lower 32-63; ids interleaved in elevation.
  const SpinningBeams h = spinning_beams(small("hdl64"));
  for (int l = 0; l < 32; ++l) {
    EXPECT_GE(h.vertical_deg[l], -8.34);
    EXPECT_LT(h.vertical_deg[32 + l], -8.8);
    EXPECT_EQ(h.firing_offset_ns[l], h.firing_offset_ns[32 + l]);  // the blocks fire together
  }
  EXPECT_FALSE(std::is_sorted(h.vertical_deg.begin(), h.vertical_deg.begin() + 32));
  EXPECT_FALSE(std::is_sorted(h.vertical_deg.rbegin() + 32, h.vertical_deg.rend()));
  EXPECT_EQ(std::max_element(h.vertical_deg.begin(), h.vertical_deg.end()) - h.vertical_deg.begin(),
            29);
}

TEST(SimSpinning, FiringTimesAndFrameStamps) {
  SpinningSimOptions o = small("vlp16", 3);
  o.order = "laser";
  const SpinningOutput out = simulate_spinning(o);
  const double col_ns = 60e9 / o.rpm / 1800;
  ASSERT_EQ(out.frames.size(), 3u);
  for (size_t k = 0; k < out.frames.size(); ++k) {
    const SpinningFrame& f = out.frames[k];
    EXPECT_EQ(f.start_ns, o.start_ns + static_cast<int64_t>(k) * 100000000);
    EXPECT_EQ(f.end_ns, o.start_ns + std::llround((k * 1800 + 1799) * col_ns) + 15 * 2304);
    for (size_t i = 0; i < f.stamp_ns.size(); ++i) {
      const int64_t want = o.start_ns + std::llround((k * 1800.0 + f.column[i]) * col_ns) +
                           2304 * static_cast<int64_t>(f.laser[i]);
      ASSERT_EQ(f.stamp_ns[i], want) << "point " << i;
      ASSERT_GE(f.stamp_ns[i], f.start_ns);
      ASSERT_LE(f.stamp_ns[i], f.end_ns);
    }
    // Poses at the frame's ends are the trajectory's there.
    const Trajectory traj = spinning_trajectory(o);
    EXPECT_TRUE(
        f.T_world_sensor_end.isApprox(traj.T_world_sensor((f.end_ns - o.start_ns) * 1e-9), 1e-12));
  }
}

// The head turns clockwise: along each laser's sweep atan2(y, x) falls from just under +pi to
// just over -pi, and each step is one column's turn plus nothing else (the point's own azimuth).
TEST(SimSpinning, EachSweepStartsAtTheBackAndTurnsClockwise) {
  for (const char* beams : {"vlp16", "hdl64", "os128"}) {
    SCOPED_TRACE(beams);
    SpinningSimOptions o = small(beams, 1);
    o.order = "laser";
    o.speed_mps = 20;
    o.yaw_rate_dps = 40;
    const SpinningOutput out = simulate_spinning(o);
    const SpinningFrame& f = out.frames[0];
    const double step = 2 * kPi / out.beams.columns;
    int wraps = 0;
    for (size_t i = 0; i + 1 < f.laser.size(); ++i) {
      const double a0 = std::atan2(f.xyz_m[3 * i + 1], f.xyz_m[3 * i]);
      const double a1 = std::atan2(f.xyz_m[3 * i + 4], f.xyz_m[3 * i + 3]);
      if (f.laser[i + 1] != f.laser[i]) {
        ++wraps;
        EXPECT_GT(a1, a0);
        continue;
      }
      const double want = -step * (f.column[i + 1] - f.column[i]);
      ASSERT_NEAR(a1 - a0, want, 2e-6) << "point " << i;
    }
    EXPECT_EQ(wraps, static_cast<int>(out.beams.vertical_deg.size()) - 1);
    // Column c fires while the head turns from c to c + 1 column steps past the back.
    for (size_t i = 0; i < f.laser.size(); ++i) {
      const double past_back = kPi - std::atan2(f.xyz_m[3 * i + 1], f.xyz_m[3 * i]);
      ASSERT_GT(past_back, f.column[i] * step - 1e-6) << "point " << i;
      ASSERT_LT(past_back, (f.column[i] + 1) * step + 1e-6) << "point " << i;
    }
  }
}

// Every point, moved by the pose at its own stamp, lands on the scene (the ground at z = 0,
// nothing below it); moved by the frame's start pose instead, a wobbling sensor's points miss.
TEST(SimSpinning, PointsAreInTheSensorFrameAtTheirOwnFiringTime) {
  SpinningSimOptions o = small("hdl64", 1);
  o.speed_mps = 15;
  o.yaw_rate_dps = 30;
  o.wobble_deg = 2;
  o.first_frame = 3;
  const SpinningOutput out = simulate_spinning(o);
  const SpinningFrame& f = out.frames[0];
  size_t ground = 0, below_with_start_pose = 0;
  for (size_t i = 0; i < f.stamp_ns.size(); ++i) {
    const Eigen::Vector3d p = world_point(o, f, i);
    ASSERT_GT(p.z(), -1e-5) << "point " << i;
    ground += std::abs(p.z()) < 1e-5;
    const Eigen::Vector3d q =
        f.T_world_sensor_start *
        Eigen::Vector3d(f.xyz_m[3 * i], f.xyz_m[3 * i + 1], f.xyz_m[3 * i + 2]);
    below_with_start_pose += q.z() < -0.02;
  }
  EXPECT_GT(ground, f.stamp_ns.size() / 4);
  EXPECT_GT(below_with_start_pose, f.stamp_ns.size() / 20);
}

TEST(SimSpinning, RoomPointsStayInTheRoom) {
  SpinningSimOptions o = small("os128", 1);
  o.scene = "room";
  o.speed_mps = 1;
  o.columns = 256;
  const SpinningOutput out = simulate_spinning(o);
  const SpinningFrame& f = out.frames[0];
  ASSERT_GT(f.stamp_ns.size(), 256u * 100);  // a closed room: nearly every ray returns
  for (size_t i = 0; i < f.stamp_ns.size(); ++i) {
    const Eigen::Vector3d p = world_point(o, f, i);
    ASSERT_TRUE(p.x() > -6 - 1e-4 && p.x() < 8 + 1e-4 && std::abs(p.y()) < 5 + 1e-4 &&
                p.z() > -1e-4 && p.z() < 3 + 1e-4)
        << "point " << i << " at " << p.transpose();
  }
}

TEST(SimSpinning, OrdersHoldTheSamePoints) {
  SpinningSimOptions o = small("hdl32", 1);
  o.columns = 400;
  auto run = [&](const char* order) {
    o.order = order;
    return simulate_spinning(o).frames[0];
  };
  const SpinningFrame firing = run("firing"), laser = run("laser"), elev = run("elevation");
  const SpinningBeams b = spinning_beams(o);
  auto keyed = [](const SpinningFrame& f) {
    std::map<std::pair<uint32_t, uint16_t>, std::vector<float>> m;
    for (size_t i = 0; i < f.laser.size(); ++i)
      m[{f.column[i], f.laser[i]}] = {f.xyz_m[3 * i], f.xyz_m[3 * i + 1], f.xyz_m[3 * i + 2]};
    return m;
  };
  EXPECT_EQ(keyed(firing), keyed(laser));
  EXPECT_EQ(keyed(firing), keyed(elev));
  for (size_t i = 1; i < firing.stamp_ns.size(); ++i) {
    ASSERT_LE(firing.stamp_ns[i - 1], firing.stamp_ns[i]);  // HDL-32E: no two fire together
    ASSERT_LE(laser.laser[i - 1], laser.laser[i]);
    ASSERT_GE(elev.ring[i - 1], elev.ring[i]);
    ASSERT_EQ(elev.ring[i], b.ring[elev.laser[i]]);
  }
}

TEST(SimSpinning, DeterministicAcrossThreadsAndPieces) {
  SpinningSimOptions o = small("vlp16", 3);
  o.noise_m = 0.03;
  o.threads = 1;
  const SpinningOutput one = simulate_spinning(o);
  o.threads = 3;
  const SpinningOutput three = simulate_spinning(o);
  o.first_frame = 2;
  o.frames = 1;
  const SpinningOutput last = simulate_spinning(o);
  for (size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(one.frames[k].xyz_m, three.frames[k].xyz_m);
    EXPECT_EQ(one.frames[k].stamp_ns, three.frames[k].stamp_ns);
  }
  EXPECT_EQ(one.frames[2].xyz_m, last.frames[0].xyz_m);
  EXPECT_EQ(one.frames[2].stamp_ns, last.frames[0].stamp_ns);
  EXPECT_TRUE(one.frames[2].T_world_sensor_start.isApprox(last.frames[0].T_world_sensor_start, 0));
}

TEST(SimSpinning, RangeNoiseHasTheRequestedSigma) {
  SpinningSimOptions o = small("vlp16", 1);
  const SpinningFrame clean = simulate_spinning(o).frames[0];
  o.noise_m = 0.05;
  const SpinningFrame noisy = simulate_spinning(o).frames[0];
  std::map<std::pair<uint32_t, uint16_t>, double> range;
  auto norm = [](const SpinningFrame& f, size_t i) {
    return std::sqrt(double(f.xyz_m[3 * i]) * f.xyz_m[3 * i] +
                     double(f.xyz_m[3 * i + 1]) * f.xyz_m[3 * i + 1] +
                     double(f.xyz_m[3 * i + 2]) * f.xyz_m[3 * i + 2]);
  };
  for (size_t i = 0; i < clean.laser.size(); ++i)
    range[{clean.column[i], clean.laser[i]}] = norm(clean, i);
  double sum = 0, sum2 = 0;
  size_t n = 0;
  for (size_t i = 0; i < noisy.laser.size(); ++i) {
    const auto it = range.find({noisy.column[i], noisy.laser[i]});
    if (it == range.end()) continue;
    const double d = norm(noisy, i) - it->second;
    sum += d;
    sum2 += d * d;
    ++n;
  }
  ASSERT_GT(n, clean.laser.size() * 9 / 10);
  EXPECT_NEAR(sum / n, 0, 0.002);
  EXPECT_NEAR(std::sqrt(sum2 / n), 0.05, 0.002);
}

TEST(SimSpinning, RejectsInconsistentOptions) {
  auto rejects = [](const SpinningSimOptions& o) {
    EXPECT_THROW(simulate_spinning(o), lidarnn::Error);
  };
  SpinningSimOptions o = small("hdl65");
  rejects(o);
  o = small("custom");  // needs vertical_deg
  rejects(o);
  o.vertical_deg = {-10, 95};
  rejects(o);
  o.vertical_deg = {-10, 10};
  o.firing_offset_ns = {0};  // one per laser
  rejects(o);
  o.firing_offset_ns = {0, 60000};  // past the 29.3 us column (2048 columns at 1000 rpm)
  o.rpm = 1000;
  rejects(o);
  o = small("vlp16");
  o.columns = 900;  // fine: VLP-16 offsets fit a 111 us column
  EXPECT_NO_THROW(spinning_beams(o));
  o.columns = 2000;  // 50 us columns: laser 15 fires 34.6 us in, still fits
  EXPECT_NO_THROW(spinning_beams(o));
  o.columns = 4000;  // 25 us: it does not
  rejects(o);
  o = small("os128");
  o.columns = 70000;  // 128 x 70000 rays a frame
  rejects(o);
  for (auto set : std::vector<void (*)(SpinningSimOptions&)>{
           [](SpinningSimOptions& x) { x.frames = 0; },
           [](SpinningSimOptions& x) { x.first_frame = -1; },
           [](SpinningSimOptions& x) { x.rpm = 10; },
           [](SpinningSimOptions& x) { x.min_range_m = 5, x.max_range_m = 1; },
           [](SpinningSimOptions& x) { x.noise_m = -1; },
           [](SpinningSimOptions& x) { x.order = "random"; },
           [](SpinningSimOptions& x) { x.scene = "moon"; },
           [](SpinningSimOptions& x) { x.speed_mps = NAN; },
           [](SpinningSimOptions& x) { x.start_ns = INT64_MAX - 1000; },
       }) {
    o = small("vlp16");
    set(o);
    rejects(o);
  }
}

}  // namespace
