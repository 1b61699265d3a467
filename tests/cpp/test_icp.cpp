// ICP recovers known transforms over every engine, the pose-transform stage's float
// and fixed-point paths, and bad input gives a flag or an error, not a crash.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <random>
#include <set>

#include "lidarnn/error.hpp"
#include "lidarnn/icp/icp.hpp"
#include "lidarnn/icp/transform.hpp"
#include "lidarnn/odometry/odometry.hpp"
#include "lidarnn/odometry/preprocess.hpp"
#include "scan_util.hpp"

namespace {

using namespace lidarnn;
using lidarnn_test::organized_scan;
using lidarnn_test::pose_xyz_yaw;

struct Scans {
  sim::Scene scene = sim::Scene::make("street", 3);
  Frame base, query;
  Eigen::Isometry3d T_base, T_query;
};

Scans make_setup(const Eigen::Isometry3d& T_query) {
  Scans s;
  s.T_base = pose_xyz_yaw(0, 0, 1.8, 0);
  s.T_query = T_query;
  s.base = organized_scan(s.scene, s.T_base);
  s.query = organized_scan(s.scene, T_query);
  return s;
}

std::vector<double> valid_points(const Frame& f) {
  std::vector<double> p;
  for (size_t c = 0; c < f.cells(); ++c)
    if (f.first.valid[c])
      p.insert(p.end(), f.first.xyz_m.begin() + 3 * c, f.first.xyz_m.begin() + 3 * c + 3);
  return p;
}

double rot_err_deg(const Eigen::Isometry3d& A, const Eigen::Isometry3d& B) {
  return Eigen::AngleAxisd((A.inverse() * B).rotation()).angle() * 180.0 / M_PI;
}

class IcpEngines : public ::testing::TestWithParam<std::string> {};

TEST_P(IcpEngines, PointToPlaneRecoversAKnownTransform) {
  const Scans s = make_setup(pose_xyz_yaw(0.6, -0.3, 1.85, 4.0, 0.5, -0.5));
  nn::BaseFrameView v{s.base.rings, s.base.columns, s.base.first.xyz_m.data(),
                      s.base.first.valid.data(), s.T_base};
  const nn::Engine engine(GetParam(), {v});
  std::vector<float> n_sensor(3 * s.base.cells());
  odometry::organized_normals(s.base.first.xyz_m.data(), s.base.first.valid.data(), 16, 900,
                              n_sensor.data());
  const icp::WorldNormals normals = {
      icp::rotate_normals(s.T_base, n_sensor.data(), s.base.cells())};
  const std::vector<double> q = odometry::voxel_subsample(valid_points(s.query).data(),
                                                          valid_points(s.query).size() / 3, 0.5);
  icp::IcpOptions o;
  o.max_correspondence_m = 1.5;
  o.kernel_scale_m = 0.5;
  const icp::IcpResult r =
      icp::register_points(engine, &normals, q.data(), q.size() / 3, s.T_base, o);
  EXPECT_TRUE(r.failure.empty()) << r.failure;
  EXPECT_TRUE(r.converged);
  // the two scans sample the scene differently: mm-level, not bit-level, agreement
  EXPECT_LT((r.T_world_sensor.translation() - s.T_query.translation()).norm(), 0.02);
  EXPECT_LT(rot_err_deg(r.T_world_sensor, s.T_query), 0.1);
  EXPECT_GT(r.computations, 0);
}

INSTANTIATE_TEST_SUITE_P(AllEngines, IcpEngines,
                         ::testing::Values("exact", "kdtree", "brute", "paper"));

TEST(MergedSearch, PerBaseEnginesEqualOneEngineOverAllBases) {
  // the odometry's search: one engine per base, merged; must equal one engine over all bases
  const sim::Scene scene = sim::Scene::make("street", 4);
  std::vector<Frame> frames;
  std::vector<nn::BaseFrameView> views;
  for (int b = 0; b < 4; ++b)
    frames.push_back(organized_scan(scene, pose_xyz_yaw(1.0 * b, 0, 1.8, 2.0 * b)));
  for (int b = 0; b < 4; ++b)
    views.push_back({16, 900, frames[b].first.xyz_m.data(), frames[b].first.valid.data(),
                     pose_xyz_yaw(1.0 * b, 0, 1.8, 2.0 * b)});
  // two bases identical: exact ties between bases, which must go to the lower one
  views[3] = views[1];
  const nn::Engine all("brute", views);
  std::vector<nn::Engine> each;
  for (const auto& v : views) each.emplace_back("exact", std::vector<nn::BaseFrameView>{v});
  std::vector<const nn::Engine*> ptrs;
  for (const auto& e : each) ptrs.push_back(&e);
  const Frame qf = organized_scan(scene, pose_xyz_yaw(1.5, 0.3, 1.8, 3.0));
  std::vector<double> q(3 * qf.cells());
  icp::transform_points(pose_xyz_yaw(1.5, 0.3, 1.8, 3.0), qf.first.xyz_m.data(), qf.cells(),
                        q.data());
  std::vector<double> qv;
  for (size_t c = 0; c < qf.cells(); c += 7)
    if (qf.first.valid[c]) qv.insert(qv.end(), q.begin() + 3 * c, q.begin() + 3 * c + 3);
  for (double cut : {0.5, 1e9}) {
    nn::QueryOptions o;
    o.max_distance_m = cut;
    nn::QueryResult a, m, scratch;
    all.query(qv.data(), qv.size() / 3, o, a);
    nn::query_merged(ptrs, qv.data(), qv.size() / 3, o, m, scratch);
    int ties = 0;
    for (size_t i = 0; i < a.n; ++i) {
      ASSERT_EQ(a.found[i], m.found[i]) << i;
      ASSERT_EQ(a.sq_dist_m2[i], m.sq_dist_m2[i]) << i;
      ASSERT_EQ(a.base[i], m.base[i]) << i;
      ASSERT_EQ(a.index[i], m.index[i]) << i;
      ties += a.found[i] && a.base[i] == 1;
    }
    EXPECT_GT(ties, 0);  // base 1 and its copy, base 3, tie: base 1 must win each time
  }
  nn::QueryOptions k5;
  k5.k = 5;
  nn::QueryResult r, scratch;
  EXPECT_THROW(nn::query_merged(ptrs, qv.data(), 1, k5, r, scratch), Error);
}

TEST(Icp, PointToPointRecoversTheSameCloudMoved) {
  // same points, moved: point-to-point must find the motion to sub-millimetre
  const Scans s = make_setup(pose_xyz_yaw(0, 0, 1.8, 0));
  const Eigen::Isometry3d T_true = pose_xyz_yaw(0.3, 0.2, 0.05, 3.0, 1.0, 0);
  nn::BaseFrameView v{16, 900, s.base.first.xyz_m.data(), s.base.first.valid.data(), s.T_base};
  const nn::Engine engine("exact", {v});
  std::vector<double> p = valid_points(s.base);
  // q = T_true^-1 p: registering q from the identity must return T_base * T_true
  std::vector<double> q(p.size());
  icp::transform_points(T_true.inverse(), p.data(), p.size() / 3, q.data());
  icp::IcpOptions o;
  o.metric = icp::Metric::kPointToPoint;
  o.kernel = icp::Kernel::kNone;
  o.max_correspondence_m = 1.0;
  o.max_iterations = 100;
  o.converged_translation_m = 1e-7;
  o.converged_rotation_rad = 1e-8;
  const icp::IcpResult r =
      icp::register_points(engine, nullptr, q.data(), q.size() / 3, s.T_base, o);
  ASSERT_TRUE(r.failure.empty()) << r.failure;
  const Eigen::Isometry3d expect = s.T_base * T_true;
  EXPECT_LT((r.T_world_sensor.translation() - expect.translation()).norm(), 1e-4);
  EXPECT_LT(rot_err_deg(r.T_world_sensor, expect), 1e-3);
  EXPECT_LT(r.rmse_m, 1e-4);
}

// A SearchState carries hints and the exact engine's carry through the iterations and into the
// next registration of the same points (the odometry's coarse-to-fine stages): the last
// iterations are answered from the carry, and the pose is the same as without the state.
TEST(Icp, SearchStateCarriesAcrossIterationsAndRegistrations) {
  const Scans s = make_setup(pose_xyz_yaw(0.4, -0.2, 1.82, 3.0));
  nn::BaseFrameView v{s.base.rings, s.base.columns, s.base.first.xyz_m.data(),
                      s.base.first.valid.data(), s.T_base};
  const nn::Engine engine("exact", {v});
  std::vector<float> n_sensor(3 * s.base.cells());
  odometry::organized_normals(s.base.first.xyz_m.data(), s.base.first.valid.data(), 16, 900,
                              n_sensor.data());
  const std::vector<double> n_world =
      icp::rotate_normals(s.T_base, n_sensor.data(), s.base.cells());
  const std::vector<icp::TargetBase> targets = {
      {engine.bases().base(0).xyz_m.data(), s.T_base, n_world.data()}};
  const icp::SearchFn search = [&](const double* q, size_t m, const nn::QueryOptions& o,
                                   nn::QueryResult& r) { engine.query(q, m, o, r); };
  const std::vector<double> q = odometry::voxel_subsample(valid_points(s.query).data(),
                                                          valid_points(s.query).size() / 3, 0.5);
  const size_t n = q.size() / 3;
  icp::IcpOptions o;
  o.max_correspondence_m = 1.5;
  o.kernel_scale_m = 0.5;
  const icp::IcpResult plain = icp::register_points(search, targets, q.data(), n, s.T_base, o);
  icp::SearchState state;
  const icp::IcpResult first =
      icp::register_points(search, targets, q.data(), n, s.T_base, o, &state);
  ASSERT_TRUE(first.failure.empty()) << first.failure;
  EXPECT_TRUE(first.T_world_sensor.isApprox(plain.T_world_sensor, 1e-12));  // answers unchanged
  EXPECT_EQ(state.hint_base.size(), n);
  EXPECT_GT(state.query_state.reused,
            state.query_state.walked);  // the last iteration, from the carry
  // a second registration from the result: its first query is answered from the carry too
  o.max_iterations = 1;
  const icp::IcpResult again =
      icp::register_points(search, targets, q.data(), n, first.T_world_sensor, o, &state);
  ASSERT_TRUE(again.failure.empty()) << again.failure;
  EXPECT_GT(state.query_state.reused, state.query_state.walked);
}

// Sensor-frame normals, rotated by ICP for the cells it matches (what the odometry gives it),
// make the same registration as world normals rotated beforehand: the same pose, bit for bit.
// Without either, point-to-plane is refused.
TEST(Icp, SensorFrameNormalsEqualWorldNormals) {
  const Scans s = make_setup(pose_xyz_yaw(0.3, 0.1, 1.8, 2.0));
  // a base pose with roll and pitch too, so the rotation of the normals is not a yaw alone
  const Eigen::Isometry3d T_base =
      s.T_base * Eigen::Isometry3d(Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitX()) *
                                   Eigen::AngleAxisd(-0.03, Eigen::Vector3d::UnitY()));
  nn::BaseFrameView v{s.base.rings, s.base.columns, s.base.first.xyz_m.data(),
                      s.base.first.valid.data(), T_base};
  const nn::Engine engine("exact", {v});
  std::vector<float> n_sensor(3 * s.base.cells());
  odometry::organized_normals(s.base.first.xyz_m.data(), s.base.first.valid.data(), 16, 900,
                              n_sensor.data());
  const std::vector<double> n_world = icp::rotate_normals(T_base, n_sensor.data(), s.base.cells());
  const float* xyz = engine.bases().base(0).xyz_m.data();
  const icp::SearchFn search = [&](const double* q, size_t m, const nn::QueryOptions& o,
                                   nn::QueryResult& r) { engine.query(q, m, o, r); };
  const std::vector<double> q = odometry::voxel_subsample(valid_points(s.query).data(),
                                                          valid_points(s.query).size() / 3, 0.5);
  icp::IcpOptions o;
  o.max_correspondence_m = 1.5;
  const icp::IcpResult world = icp::register_points(
      search, {{xyz, T_base, n_world.data(), nullptr}}, q.data(), q.size() / 3, T_base, o);
  const icp::IcpResult sensor = icp::register_points(
      search, {{xyz, T_base, nullptr, n_sensor.data()}}, q.data(), q.size() / 3, T_base, o);
  ASSERT_TRUE(world.failure.empty()) << world.failure;
  EXPECT_GT(world.iterations, 1);
  EXPECT_EQ(world.iterations, sensor.iterations);
  EXPECT_EQ(world.T_world_sensor.matrix(), sensor.T_world_sensor.matrix());
  EXPECT_THROW(icp::register_points(search, {{xyz, T_base, nullptr, nullptr}}, q.data(),
                                    q.size() / 3, T_base, o),
               Error);
}

TEST(Icp, TooFewCorrespondencesAndDivergenceAreFlagged) {
  const Scans s = make_setup(pose_xyz_yaw(0, 0, 1.8, 0));
  nn::BaseFrameView v{16, 900, s.base.first.xyz_m.data(), s.base.first.valid.data(), s.T_base};
  const nn::Engine engine("exact", {v});
  // points 500 m away: nothing within the cut-off
  std::vector<double> far = {500, 0, 0, 500, 1, 0, 500, 2, 0};
  icp::IcpOptions o;
  o.metric = icp::Metric::kPointToPoint;
  icp::IcpResult r = icp::register_points(engine, nullptr, far.data(), 3, s.T_base, o);
  EXPECT_NE(r.failure.find("too few"), std::string::npos);
  EXPECT_TRUE(r.T_world_sensor.isApprox(s.T_base));  // left at the start pose
  // a step limit of zero: any increment counts as divergence
  std::vector<double> p = valid_points(s.base);
  o.max_step_translation_m = 0;
  o.max_step_rotation_rad = 0;
  r = icp::register_points(engine, nullptr, p.data(), p.size() / 3, pose_xyz_yaw(0.2, 0, 1.8, 0),
                           o);
  EXPECT_NE(r.failure.find("diverged"), std::string::npos);
  // point-to-plane without normals, non-finite start: errors
  o.metric = icp::Metric::kPointToPlane;
  EXPECT_THROW(icp::register_points(engine, nullptr, p.data(), 1, s.T_base, o), Error);
  Eigen::Isometry3d bad = s.T_base;
  bad(0, 3) = NAN;
  EXPECT_THROW(icp::register_points(engine, nullptr, p.data(), 1, bad, icp::IcpOptions{}), Error);
}

TEST(PoseTransform, FixedPathMatchesTheKernelAndFloatWithinAMillimetre) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  const Eigen::Isometry3d T = pose_xyz_yaw(12.345, -6.789, 1.5, 37.0, 2.0, -1.0);
  const fixed::PoseQ q = icp::quantize_pose(T);
  std::vector<fixed::Xyz32> p(1000), out(1000);
  for (auto& x : p)
    x = {int32_t(100000 * u(rng)), int32_t(100000 * u(rng)), int32_t(5000 * u(rng))};
  icp::transform_points_fixed(q, p.data(), p.size(), out.data());
  for (size_t i = 0; i < p.size(); ++i) {
    ASSERT_EQ(out[i], fixed::transform(q, p[i]));
    const Eigen::Vector3d f = T * (Eigen::Vector3d(p[i].x, p[i].y, p[i].z) / 1000.0);
    // pose quantisation (2^-23 on R: <= 0.02 mm at 100 m; 1/16 mm on t) + final rounding 0.5 mm
    EXPECT_LE(std::abs(out[i].x - f.x() * 1000), 0.6);
    EXPECT_LE(std::abs(out[i].y - f.y() * 1000), 0.6);
    EXPECT_LE(std::abs(out[i].z - f.z() * 1000), 0.6);
  }
  Eigen::Isometry3d bad = T;
  bad(1, 3) = INFINITY;
  EXPECT_THROW(icp::quantize_pose(bad), Error);
  bad = T;
  bad(1, 3) = 2e5;  // 200 km: beyond 1/16 mm in int32
  EXPECT_THROW(icp::quantize_pose(bad), Error);
}

TEST(PoseTransform, FloatPathEqualsTheEnginesWorldPoints) {
  const Scans s = make_setup(pose_xyz_yaw(0, 0, 1.8, 0));
  const Eigen::Isometry3d T = pose_xyz_yaw(3, 4, 1.8, 30);
  nn::BaseFrameView v{16, 900, s.base.first.xyz_m.data(), s.base.first.valid.data(), T};
  const nn::BaseSet set({v});
  std::vector<double> w(3 * s.base.cells());
  icp::transform_points(T, s.base.first.xyz_m.data(), s.base.cells(), w.data());
  const auto& b = set.base(0);
  for (size_t i = 0; i < b.cell.size(); ++i) {
    ASSERT_EQ(w[3 * size_t(b.cell[i])], b.wx[i]);
    ASSERT_EQ(w[3 * size_t(b.cell[i]) + 1], b.wy[i]);
    ASSERT_EQ(w[3 * size_t(b.cell[i]) + 2], b.wz[i]);
  }
}

TEST(Motion, ConstantVelocityAndDeskew) {
  const Eigen::Isometry3d A = pose_xyz_yaw(0, 0, 0, 0), B = pose_xyz_yaw(1, 0.1, 0, 6);
  const Eigen::Isometry3d C = icp::predict_constant_velocity(A, B);
  EXPECT_TRUE((B.inverse() * C).isApprox(A.inverse() * B, 1e-12));
  // half the interval ahead: half the twist
  const Eigen::Isometry3d H = icp::predict_constant_velocity(A, B, 0.1, 0.05);
  EXPECT_NEAR(rot_err_deg(B, H), 3.0, 1e-9);
  // deskew at s = 1 is the whole motion, at s = 0 nothing
  const float p[6] = {10, 0, 0, 10, 0, 0};
  const double sv[2] = {0, 1};
  double out[6];
  icp::deskew(B, sv, p, 2, out);
  EXPECT_DOUBLE_EQ(out[0], 10);
  const Eigen::Vector3d moved = B * Eigen::Vector3d(10, 0, 0);
  EXPECT_NEAR(out[3], moved.x(), 1e-9);
  EXPECT_NEAR(out[4], moved.y(), 1e-9);
}

// The series path (small angles) and the libm path (large ones) agree with the rotation by
// AngleAxis(s * angle) to rounding, for any axis, sign of s, and points up to 200 m away.
// se3_interpolate is the one-parameter subgroup through delta: s = 1 gives delta, fractions
// compose, s and -s are inverse; and the translation is the arc's, not the chord's.
TEST(Motion, InterpolationIsTheConstantTwistThroughDelta) {
  std::mt19937 rng(43);
  std::uniform_real_distribution<double> u(-1, 1);
  const auto near = [](const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
    return (a.matrix() - b.matrix()).cwiseAbs().maxCoeff();
  };
  for (const double angle_deg : {0.0, 1e-7, 0.5, 6.0, 30.0, 170.0}) {
    Eigen::Vector3d axis(u(rng), u(rng), u(rng));
    axis.normalize();
    Eigen::Isometry3d delta = Eigen::Isometry3d::Identity();
    delta.linear() = Eigen::AngleAxisd(angle_deg * M_PI / 180, axis).toRotationMatrix();
    delta.translation() = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 2;
    EXPECT_LT(near(icp::se3_interpolate(delta, 1.0), delta), 1e-12) << angle_deg;
    EXPECT_LT(near(icp::se3_interpolate(delta, 0.0), Eigen::Isometry3d::Identity()), 1e-15)
        << angle_deg;
    const Eigen::Isometry3d tenth = icp::se3_interpolate(delta, 0.1);
    Eigen::Isometry3d acc = Eigen::Isometry3d::Identity();
    for (int i = 0; i < 3; ++i) acc = acc * tenth;
    EXPECT_LT(near(acc, icp::se3_interpolate(delta, 0.3)), 1e-12) << angle_deg;
    EXPECT_LT(near(icp::se3_interpolate(delta, -0.4) * icp::se3_interpolate(delta, 0.4),
                   Eigen::Isometry3d::Identity()),
              1e-12)
        << angle_deg;
  }
  // a quarter turn about z while moving 1 m along the chord x: the path is a circle arc, its
  // middle off the chord's middle by the sagitta, r (1 - cos 45 deg) with r = 1 / (2 sin 45 deg)
  Eigen::Isometry3d q = Eigen::Isometry3d::Identity();
  q.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  q.translation() = Eigen::Vector3d(1, 0, 0);
  const Eigen::Vector3d mid = icp::se3_interpolate(q, 0.5).translation();
  const double r = 1 / (2 * std::sin(M_PI / 4));
  EXPECT_NEAR(mid.x(), 0.5, 1e-12);
  EXPECT_NEAR(std::abs(mid.y()), r * (1 - std::cos(M_PI / 4)), 1e-12);
}

TEST(Motion, DeskewMatchesAngleAxisAtEveryAngle) {
  std::mt19937 rng(41);
  std::uniform_real_distribution<double> u(-1, 1);
  for (const double angle_deg : {0.0, 1e-6, 0.5, 6.0, 14.0, 14.4, 30.0, 170.0}) {
    Eigen::Vector3d axis(u(rng), u(rng), u(rng));
    axis.normalize();
    Eigen::Isometry3d delta = Eigen::Isometry3d::Identity();
    delta.linear() = Eigen::AngleAxisd(angle_deg * M_PI / 180, axis).toRotationMatrix();
    delta.translation() = Eigen::Vector3d(u(rng), u(rng), u(rng)) * 2;
    const Eigen::AngleAxisd aa(delta.rotation());
    std::vector<float> p;
    std::vector<double> s;
    for (int i = 0; i < 200; ++i) {
      for (int k = 0; k < 3; ++k) p.push_back(static_cast<float>(200 * u(rng)));
      s.push_back(i % 50 == 0 ? -0.3 : 1.2 * (u(rng) + 1) / 2);
    }
    std::vector<double> out(p.size());
    icp::deskew(delta, s.data(), p.data(), s.size(), out.data());
    for (size_t i = 0; i < s.size(); ++i) {
      const Eigen::Vector3d q(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
      // the rotation by Eigen's AngleAxis, the translation the twist's (checked above)
      const Eigen::Vector3d want = Eigen::AngleAxisd(aa.angle() * s[i], aa.axis()) * q +
                                   icp::se3_interpolate(delta, s[i]).translation();
      for (int k = 0; k < 3; ++k)
        ASSERT_NEAR(out[3 * i + k], want[k], 1e-12 * 200) << angle_deg << " deg, point " << i;
    }
  }
  // non-finite points and stamps are left as they are
  const float bad[6] = {NAN, 1, 2, 3, 4, 5};
  const double sb[2] = {0.5, NAN};
  double ob[6];
  icp::deskew(pose_xyz_yaw(1, 0, 0, 5), sb, bad, 2, ob);
  EXPECT_TRUE(std::isnan(ob[0]));
  EXPECT_EQ(ob[1], 1);
  EXPECT_EQ(ob[3], 3);
  EXPECT_EQ(ob[5], 5);
}

}  // namespace

// One point per voxel, the first in input order, whatever the signs and repeats: against a
// std::set of floor(p / voxel) triples.
TEST(VoxelSubsample, FirstPointOfEveryVoxelInInputOrder) {
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> u(-60, 60);
  std::vector<double> p;
  for (int i = 0; i < 20000; ++i) p.insert(p.end(), {u(rng), u(rng), 0.05 * u(rng)});
  p.insert(p.end(), p.begin(), p.begin() + 3000);                             // repeats
  p.insert(p.end(), {-0.0, 0.0, 0.0, -1e-12, 0.0, 0.0, 0.999999, 0.0, 0.0});  // voxel borders
  for (double voxel : {1.0, 0.3}) {
    std::set<std::array<int64_t, 3>> seen;
    std::vector<double> want;
    for (size_t i = 0; i < p.size() / 3; ++i) {
      const std::array<int64_t, 3> key = {static_cast<int64_t>(std::floor(p[3 * i] / voxel)),
                                          static_cast<int64_t>(std::floor(p[3 * i + 1] / voxel)),
                                          static_cast<int64_t>(std::floor(p[3 * i + 2] / voxel))};
      if (seen.insert(key).second)
        want.insert(want.end(), p.begin() + 3 * i, p.begin() + 3 * i + 3);
    }
    EXPECT_EQ(odometry::voxel_subsample(p.data(), p.size() / 3, voxel), want) << voxel;
  }
  EXPECT_EQ(odometry::voxel_subsample(p.data(), 5, 0.0).size(), 15u);  // 0: every point
  EXPECT_TRUE(odometry::voxel_subsample(p.data(), 0, 1.0).empty());
}

// Base thinning keeps, of the valid finite cells, the first in scan order of each voxel: against
// a std::set of floor(p / voxel) triples; invalid or non-finite cells are never kept.
TEST(VoxelThin, FirstValidCellOfEveryVoxelInScanOrder) {
  std::mt19937 rng(37);
  std::uniform_real_distribution<float> u(-30, 30);
  const size_t cells = 16 * 900;
  std::vector<float> xyz(3 * cells);
  std::vector<uint8_t> valid(cells);
  for (size_t c = 0; c < cells; ++c) {
    for (int k = 0; k < 3; ++k) xyz[3 * c + k] = k == 2 ? 0.02f * u(rng) : u(rng);
    // runs of close points, as along a ring: a cell often shares its predecessor's voxel
    if (c % 4 != 0)
      for (int k = 0; k < 3; ++k) xyz[3 * c + k] = xyz[3 * (c - 1) + k] + 0.03f;
    valid[c] = c % 7 != 0;
    if (c % 97 == 0) xyz[3 * c + 1] = NAN;
  }
  for (double voxel : {0.2, 1.0}) {
    std::set<std::array<int64_t, 3>> seen;
    std::vector<uint8_t> want(cells, 0);
    for (size_t c = 0; c < cells; ++c) {
      const float* p = xyz.data() + 3 * c;
      if (!valid[c] || !std::isfinite(p[1])) continue;
      const std::array<int64_t, 3> key = {static_cast<int64_t>(std::floor(p[0] / voxel)),
                                          static_cast<int64_t>(std::floor(p[1] / voxel)),
                                          static_cast<int64_t>(std::floor(p[2] / voxel))};
      want[c] = seen.insert(key).second;
    }
    const std::vector<uint8_t> got = odometry::voxel_thin(xyz.data(), valid.data(), cells, voxel);
    EXPECT_EQ(got, want) << voxel;
    EXPECT_LT(std::count(got.begin(), got.end(), 1), std::count(valid.begin(), valid.end(), 1));
  }
  EXPECT_EQ(odometry::voxel_thin(xyz.data(), valid.data(), cells, 0.0), valid);  // 0: every cell
}

// Far points (beyond 2^31 voxels, where the vectorized keys hand over to the scalar ones) and
// near ones in one scan: the same cells as a set of the keys' documented form, 21 bits an axis.
TEST(VoxelThin, FarPointsKeepTheirOwnVoxels) {
  std::mt19937 rng(43);
  std::uniform_real_distribution<float> u(-1, 1);
  const size_t cells = 4 * 333;
  const double voxel = 0.2;
  std::vector<float> xyz(3 * cells);
  std::vector<uint8_t> valid(cells, 1);
  for (size_t c = 0; c < cells; ++c) {
    const float base = (c / 7) % 3 == 0 ? 6e8f : 0.0f;  // runs of far points among near ones
    xyz[3 * c] = base + 3 * u(rng);
    xyz[3 * c + 1] = 3 * u(rng);
    xyz[3 * c + 2] = 0.5f * u(rng);
  }
  std::set<std::array<int64_t, 3>> seen;
  std::vector<uint8_t> want(cells, 0);
  for (size_t c = 0; c < cells; ++c) {
    std::array<int64_t, 3> key{};
    for (int k = 0; k < 3; ++k)
      key[size_t(k)] =
          (static_cast<int64_t>(std::floor(double(xyz[3 * c + k]) / voxel)) + (1 << 20)) & 0x1FFFFF;
    want[c] = seen.insert(key).second;
  }
  EXPECT_EQ(odometry::voxel_thin(xyz.data(), valid.data(), cells, voxel), want);
}

// Bases thinned together: a base keeps a thinned cell only where no earlier base keeps a point in
// the same world voxel (against a std::set of floor(T p / voxel) triples); the first base keeps
// its whole thinning, a base seen twice adds nothing, and with no voxel size every cell stays.
TEST(ThinTogether, ALaterBaseSkipsTheVoxelsEarlierBasesHold) {
  std::mt19937 rng(41);
  std::uniform_real_distribution<float> u(-10, 10);
  const size_t cells = 4 * 500;
  const double voxel = 0.5;
  std::vector<std::vector<float>> xyz(3, std::vector<float>(3 * cells));
  std::vector<uint8_t> valid(cells);
  for (size_t c = 0; c < cells; ++c) valid[c] = c % 5 != 0;
  std::vector<Eigen::Isometry3d> T(3, Eigen::Isometry3d::Identity());
  T[1].translation() << 0.3, -0.2, 0.1;
  T[1].linear() = Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T[2] = T[1];  // base 2: base 1's frame again
  for (auto& f : xyz)
    for (float& v : f) v = u(rng);
  xyz[2] = xyz[1];
  std::vector<odometry::BaseVoxels> voxels;
  std::vector<std::vector<uint8_t>> thinned, searched(3, std::vector<uint8_t>(cells, 7));
  for (size_t b = 0; b < 3; ++b) {
    thinned.push_back(odometry::voxel_thin(xyz[b].data(), valid.data(), cells, voxel));
    voxels.push_back(odometry::base_voxels(
        xyz[b].data(), odometry::voxel_thin_cells(xyz[b].data(), valid.data(), cells, voxel), T[b],
        voxel));
  }
  odometry::thin_together({&voxels[0], &voxels[1], &voxels[2]},
                          {searched[0].data(), searched[1].data(), searched[2].data()}, cells);
  std::set<std::array<int64_t, 3>> claimed;
  for (size_t b = 0; b < 3; ++b) {
    std::vector<uint8_t> want(cells, 0);
    std::vector<std::array<int64_t, 3>> kept;
    for (size_t c = 0; c < cells; ++c) {
      if (!thinned[b][c]) continue;
      const float* p = xyz[b].data() + 3 * c;
      const Eigen::Vector3d w = T[b] * Eigen::Vector3d(p[0], p[1], p[2]);
      const std::array<int64_t, 3> key = {static_cast<int64_t>(std::floor(w.x() / voxel)),
                                          static_cast<int64_t>(std::floor(w.y() / voxel)),
                                          static_cast<int64_t>(std::floor(w.z() / voxel))};
      if (claimed.count(key)) continue;
      want[c] = 1;
      kept.push_back(key);
    }
    claimed.insert(kept.begin(), kept.end());
    EXPECT_EQ(searched[b], want) << "base " << b;
  }
  EXPECT_EQ(searched[0], thinned[0]);
  EXPECT_LT(std::count(searched[1].begin(), searched[1].end(), 1),
            std::count(thinned[1].begin(), thinned[1].end(), 1));
  EXPECT_EQ(std::count(searched[2].begin(), searched[2].end(), 1), 0);
  // no voxel size (every cell searched): nothing is dropped
  const auto every = [&](size_t b) {
    return odometry::base_voxels(
        xyz[b].data(), odometry::voxel_thin_cells(xyz[b].data(), valid.data(), cells, 0.0), T[b],
        0.0);
  };
  const odometry::BaseVoxels all0 = every(1), all1 = every(2);
  odometry::thin_together({&all0, &all1}, {searched[0].data(), searched[1].data()}, cells);
  EXPECT_EQ(searched[0], valid);
  EXPECT_EQ(searched[1], valid);
}
