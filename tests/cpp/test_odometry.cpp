// The odometry: its loop over simulated scans (a known path, bad frames flagged, pose guesses,
// incomplete frames) and its preprocessing (organized normals).
#include <gtest/gtest.h>

#include <cmath>

#include "lidarnn/error.hpp"
#include "lidarnn/odometry/odometry.hpp"
#include "lidarnn/odometry/preprocess.hpp"
#include "scan_util.hpp"

namespace {

using namespace lidarnn;

TEST(OrganizedNormals, PlanesGiveTheirNormals) {
  // a flat floor z = -1.8 seen by a 16-ring scan: normals (0, 0, 1) facing the sensor wherever
  // the cell and its ring and column neighbours all lie on the floor (at an edge a neighbour
  // may be on the wall: organized normals are rough there, by design cheap)
  const sim::Scene scene = sim::Scene::make("room", 1);
  const Frame f = lidarnn_test::organized_scan(scene, lidarnn_test::pose_xyz_yaw(0, 0, 1.8, 0));
  std::vector<float> n(3 * f.cells());
  odometry::organized_normals(f.first.xyz_m.data(), f.first.valid.data(), 16, 900, n.data());
  const auto on_floor = [&](int r, int c) {
    if (r < 0 || r >= 16) return true;  // no neighbour there
    const size_t cell = size_t(r) * 900 + (c + 900) % 900;
    return f.first.valid[cell] && std::abs(f.first.xyz_m[3 * cell + 2] + 1.8f) < 1e-3f;
  };
  int floor = 0, good = 0;
  for (int r = 0; r < 16; ++r) {
    for (int c = 0; c < 900; ++c) {
      if (!on_floor(r, c) || r == 15 || !f.first.valid[size_t(r) * 900 + c]) continue;
      if (!on_floor(r - 1, c) || !on_floor(r + 1, c) || !on_floor(r, c - 1) || !on_floor(r, c + 1))
        continue;
      ++floor;
      good += n[3 * (size_t(r) * 900 + c) + 2] > 0.999f;
    }
  }
  ASSERT_GT(floor, 100);  // 111 such cells in this room
  EXPECT_EQ(good, floor);
}

// The query points: the valid cells inside the range gate, one per voxel, the first in scan
// order; against voxel_subsample of the cells picked by a plain loop, twice (the second sized by
// the first).
TEST(Preprocessor, QueryPointsAreTheFirstGatedCellOfEachVoxel) {
  const sim::Scene scene = sim::Scene::make("street", 4);
  const Frame f = lidarnn_test::organized_scan(scene, lidarnn_test::pose_xyz_yaw(1, 2, 1.8, 10));
  for (double voxel : {1.0, 0.3}) {
    odometry::Preprocessor::Options o;
    o.voxel_m = voxel;
    o.min_range_m = 2.0;
    o.max_range_m = 40.0;
    odometry::Preprocessor pre(o);
    std::vector<double> gated;
    for (size_t c = 0; c < f.cells(); ++c) {
      const float* p = f.first.xyz_m.data() + 3 * c;
      const double r2 = double(p[0]) * p[0] + double(p[1]) * p[1] + double(p[2]) * p[2];
      if (f.first.valid[c] && r2 >= 4.0 && r2 <= 1600.0) gated.insert(gated.end(), p, p + 3);
    }
    const std::vector<double> want =
        odometry::voxel_subsample(gated.data(), gated.size() / 3, voxel);
    ASSERT_GT(want.size(), 30u);
    EXPECT_EQ(pre.query_points(f, f.first.xyz_m.data()), want) << voxel;
    EXPECT_EQ(pre.query_points(f, f.first.xyz_m.data()), want) << voxel;
  }
}

TEST(Odometry, FollowsAKnownPathAndFlagsBadFrames) {
  const sim::Scene scene = sim::Scene::make("street", 2);
  odometry::OdometryConfig cfg;
  cfg.deskew = false;  // these scans have no motion within the sweep
  odometry::Odometry odo(cfg);
  Eigen::Isometry3d T0 = Eigen::Isometry3d::Identity();
  for (int i = 0; i < 12; ++i) {
    // 8 m/s and 10 deg/s at 10 Hz
    const Eigen::Isometry3d T_true =
        lidarnn_test::pose_xyz_yaw(0.8 * i, 0.004 * i * i, 1.8, 1.0 * i);
    if (i == 0) T0 = T_true;
    Frame f = lidarnn_test::organized_scan(scene, T_true, 900, 1'000'000'000 + i * 100'000'000, i);
    if (i == 5) {  // a frame with every cell invalid: flagged, the loop goes on
      std::fill(f.first.valid.begin(), f.first.valid.end(), 0);
      const auto r = odo.register_frame(f);
      EXPECT_FALSE(r.ok);
      EXPECT_NE(r.flag.find("no valid cell"), std::string::npos);
      continue;
    }
    const auto r = odo.register_frame(f);
    ASSERT_TRUE(r.ok) << "frame " << i << ": " << r.flag;
    const Eigen::Isometry3d expect = T0.inverse() * T_true;
    EXPECT_LT((r.T_world_sensor.translation() - expect.translation()).norm(), 0.05) << i;
    EXPECT_LT(Eigen::AngleAxisd((r.T_world_sensor.inverse() * expect).rotation()).angle(),
              0.5 * M_PI / 180)
        << i;  // 11 frames: a few 0.01 deg of yaw drift each
  }
  EXPECT_LE(odo.cache_stats().bases, 5u);
  Frame empty;
  EXPECT_FALSE(odo.register_frame(empty).ok);
  Frame torn = lidarnn_test::organized_scan(scene, T0, 900, 3'000'000'000, 20);
  torn.first.stamp_ns.resize(10);  // arrays that disagree: flagged, not read past their end
  EXPECT_NE(odo.register_frame(torn).flag.find("inconsistent"), std::string::npos);
  odometry::OdometryConfig bad;
  bad.engine = "nope";
  EXPECT_THROW(odometry::Odometry{bad}, Error);
}

TEST(Odometry, APoseGuessStartsTheMatchAndIsCheckedFirst) {
  const sim::Scene scene = sim::Scene::make("street", 2);
  odometry::OdometryConfig cfg;
  cfg.deskew = false;
  // 1.5 m and 4 deg in one frame: no motion known, the second frame's stages start at 4 m
  const Eigen::Isometry3d T0 = lidarnn_test::pose_xyz_yaw(0, 0, 1.8, 0);
  const Eigen::Isometry3d T1 = lidarnn_test::pose_xyz_yaw(1.5, 0.1, 1.8, 4.0);
  const Frame f0 = lidarnn_test::organized_scan(scene, T0, 900, 1'000'000'000, 0);
  const Frame f1 = lidarnn_test::organized_scan(scene, T1, 900, 1'100'000'000, 1);
  const Eigen::Isometry3d truth = T0.inverse() * T1;
  odometry::Odometry plain(cfg), guided(cfg);
  plain.register_frame(f0);
  guided.register_frame(f0);
  const auto a = plain.register_frame(f1);
  // a guess 5 cm and 0.3 deg off (wheel odometry, an IMU): the fine stage alone from it
  const Eigen::Isometry3d guess = truth * lidarnn_test::pose_xyz_yaw(0.05, 0, 0, 0.3);
  Eigen::Isometry3d bad = guess;
  bad.matrix()(0, 0) = std::nan("");
  EXPECT_THROW(guided.register_frame(f1, &bad), Error);
  bad = guess;
  bad.linear() *= 2.0;  // not a rotation
  EXPECT_THROW(guided.register_frame(f1, &bad), Error);
  const auto b = guided.register_frame(f1, &guess);  // the rejected guesses left no trace
  ASSERT_TRUE(a.ok && b.ok) << a.flag << b.flag;
  EXPECT_LT(b.iterations, a.iterations);
  EXPECT_LT(2 * b.computations, a.computations);
  EXPECT_LT((a.T_world_sensor.translation() - truth.translation()).norm(), 0.02);
  EXPECT_LT((b.T_world_sensor.translation() - a.T_world_sensor.translation()).norm(), 1e-3);
  // a guess on the first frame is its pose
  odometry::Odometry placed(cfg);
  EXPECT_TRUE(placed.register_frame(f0, &T1).T_world_sensor.isApprox(T1, 1e-12));
}

TEST(Odometry, AnIncompleteFrameIsSkippedUnlessIncluded) {
  // a partial first sweep must not become the world and the base the next frames match
  const sim::Scene scene = sim::Scene::make("street", 2);
  odometry::OdometryConfig cfg;
  cfg.deskew = false;
  const Eigen::Isometry3d T0 = lidarnn_test::pose_xyz_yaw(0, 0, 1.8, 0);
  const Eigen::Isometry3d T1 = lidarnn_test::pose_xyz_yaw(0.5, 0, 1.8, 1.0);
  Frame partial = lidarnn_test::organized_scan(scene, lidarnn_test::pose_xyz_yaw(3, 2, 1.8, 30),
                                               900, 900'000'000, 0);
  partial.complete = false;
  const Frame f0 = lidarnn_test::organized_scan(scene, T0, 900, 1'000'000'000, 1);
  const Frame f1 = lidarnn_test::organized_scan(scene, T1, 900, 1'100'000'000, 2);
  odometry::Odometry odo(cfg);
  const auto skipped = odo.register_frame(partial);
  EXPECT_FALSE(skipped.ok);
  EXPECT_NE(skipped.flag.find("incomplete revolution"), std::string::npos);
  EXPECT_TRUE(skipped.T_world_sensor.isApprox(cfg.T_world_first));
  EXPECT_EQ(odo.cache_stats().bases, 0u);
  EXPECT_TRUE(odo.poses().empty());
  ASSERT_TRUE(odo.register_frame(f0).ok);  // the world
  const auto r = odo.register_frame(f1);
  ASSERT_TRUE(r.ok) << r.flag;
  EXPECT_LT((r.T_world_sensor.translation() - (T0.inverse() * T1).translation()).norm(), 0.02);

  cfg.include_incomplete = true;
  odometry::Odometry all(cfg);
  EXPECT_TRUE(all.register_frame(partial).ok);  // registered: the first frame, the world
  EXPECT_EQ(all.poses().size(), 1u);
}

// Threads split a frame's points (search, deskew, normals): each point is computed alone and the
// sums are taken in one order, so every pose and count is the same for any number of threads.
TEST(Odometry, TheThreadCountChangesNoResult) {
  const sim::Scene scene = sim::Scene::make("street", 2);
  std::vector<std::vector<odometry::FrameResult>> runs;
  for (const int threads : {1, 2, 3}) {
    odometry::OdometryConfig cfg;
    cfg.threads = threads;
    odometry::Odometry odo(cfg);
    runs.emplace_back();
    for (int i = 0; i < 8; ++i) {
      const Eigen::Isometry3d T = lidarnn_test::pose_xyz_yaw(0.8 * i, 0.004 * i * i, 1.8, 1.0 * i);
      const Frame f =
          lidarnn_test::organized_scan(scene, T, 900, 1'000'000'000 + i * 100'000'000, i);
      runs.back().push_back(odo.register_frame(f));
    }
  }
  for (size_t t = 1; t < runs.size(); ++t)
    for (size_t i = 0; i < runs[0].size(); ++i) {
      const odometry::FrameResult &a = runs[0][i], &b = runs[t][i];
      ASSERT_TRUE(a.ok) << a.flag;
      EXPECT_EQ(a.T_world_sensor.matrix(), b.T_world_sensor.matrix()) << "frame " << i;
      EXPECT_EQ(a.iterations, b.iterations);
      EXPECT_EQ(a.correspondences, b.correspondences);
      EXPECT_EQ(a.computations, b.computations);
      EXPECT_EQ(a.base, b.base);
      EXPECT_EQ(a.nn_dist_m, b.nn_dist_m);
    }
  odometry::OdometryConfig bad;
  bad.threads = 0;
  EXPECT_THROW(odometry::Odometry{bad}, Error);
}

}  // namespace
