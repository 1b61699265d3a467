// The ray-cast scenes and query sets the NN engine tests share (test_exact_search.cpp,
// test_brute_force.cpp): organized frames cast analytically (ground, room walls, boxes) with the
// frame contract's geometry, per-channel horizontal offsets and a lens offset, so a point's real
// direction differs from its cell's nominal one.
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "lidarnn/nn/base_set.hpp"

namespace nn_scenes {

using namespace lidarnn::nn;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

struct Box {
  Eigen::Vector3d lo, hi;
};

// Scene in the world frame: ground z = 0, room walls up to 6 m (open above), a few boxes.
inline const Box kRoom{{-35, -30, 0}, {45, 25, 6}};
inline const std::vector<Box> kBoxes = {{{5, -2, 0}, {8, 1, 2.5}},
                                        {{-12, 6, 0}, {-9, 10, 3}},
                                        {{15, 10, 0}, {18, 13, 1.5}},
                                        {{2, -6, 0}, {2.3, -5.7, 4}},
                                        {{-6, -9, 0}, {-2, -8, 1}}};

// First hit of o + t d (t > 0) with the scene, or +inf.
inline double cast(const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  double t = kInf;
  for (int a = 0; a < 3; ++a) {  // inside the room: leave it through a wall or the ground
    if (d[a] > 0 && a < 2) t = std::min(t, (kRoom.hi[a] - o[a]) / d[a]);
    if (d[a] < 0) t = std::min(t, (kRoom.lo[a] - o[a]) / d[a]);
  }
  if (std::isfinite(t) && o.z() + t * d.z() > kRoom.hi.z()) t = kInf;  // over the wall: sky
  for (const Box& b : kBoxes) {                                        // slab test
    double t0 = 0, t1 = kInf;
    for (int a = 0; a < 3; ++a) {
      if (d[a] == 0) {
        if (o[a] < b.lo[a] || o[a] > b.hi[a]) t1 = -1;
        continue;
      }
      double u = (b.lo[a] - o[a]) / d[a], v = (b.hi[a] - o[a]) / d[a];
      if (u > v) std::swap(u, v);
      t0 = std::max(t0, u);
      t1 = std::min(t1, v);
    }
    if (t0 <= t1 && t0 > 0) t = std::min(t, t0);
  }
  return t;
}

struct Sensor {
  int rings = 16, columns = 900;
  double lens_m = 0;        ///< RX of the frame contract
  bool offsets = false;     ///< per-channel horizontal offsets of a few degrees
  double holes = 0.02;      ///< fraction of cells without return
  int dropped_columns = 0;  ///< a dropped packet: a run of empty columns
};

struct Frame {
  int rings = 0, columns = 0;
  std::vector<float> xyz;  // sensor frame, NaN where invalid
  Eigen::Isometry3d T_world_sensor;
};

inline Frame scan(const Sensor& s, const Eigen::Isometry3d& T, std::mt19937& rng) {
  Frame f{s.rings, s.columns, std::vector<float>(3 * s.rings * s.columns, NAN), T};
  std::uniform_real_distribution<double> u01(0, 1);
  const int drop0 = static_cast<int>(u01(rng) * s.columns);
  for (int r = 0; r < s.rings; ++r) {
    const double w = (-15.0 + 30.0 * r / (s.rings - 1)) * kDeg;
    const double hoff = s.offsets ? 4.0 * std::sin(1.7 * r + 0.3) * kDeg : 0.0;
    for (int c = 0; c < s.columns; ++c) {
      if ((c - drop0 + s.columns) % s.columns < s.dropped_columns || u01(rng) < s.holes) continue;
      const double alpha = 2 * kPi * c / s.columns, theta = alpha + hoff;
      const Eigen::Vector3d o(s.lens_m * std::cos(alpha), -s.lens_m * std::sin(alpha), 0);
      const Eigen::Vector3d d(std::cos(w) * std::cos(theta), -std::cos(w) * std::sin(theta),
                              std::sin(w));
      const double t = cast(T * o, T.linear() * d);
      if (!(t >= 0.4 && t <= 200)) continue;
      const Eigen::Vector3d p = o + t * d;
      float* x = &f.xyz[3 * (r * s.columns + c)];
      x[0] = static_cast<float>(p.x());
      x[1] = static_cast<float>(p.y());
      x[2] = static_cast<float>(p.z());
    }
  }
  return f;
}

// A sensor pose in the room: translation up to `shift_m`, yaw up to 180 deg, and either a small
// tilt or (any_rotation) a rotation about a random axis by up to 180 deg.
inline Eigen::Isometry3d random_pose(std::mt19937& rng, double shift_m, bool any_rotation) {
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(shift_m * u(rng), shift_m * u(rng), 1.8 + 0.2 * u(rng));
  if (any_rotation) {
    const Eigen::Vector3d axis = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
    T.linear() = Eigen::AngleAxisd(kPi * std::abs(u(rng)), axis).toRotationMatrix();
  } else {
    T.linear() = (Eigen::AngleAxisd(kPi * u(rng), Eigen::Vector3d::UnitZ()) *
                  Eigen::AngleAxisd(5 * kDeg * u(rng), Eigen::Vector3d::UnitX()) *
                  Eigen::AngleAxisd(5 * kDeg * u(rng), Eigen::Vector3d::UnitY()))
                     .toRotationMatrix();
  }
  return T;
}

// The views point into `frames`, which must outlive them (no temporaries).
inline std::vector<BaseFrameView> views(const std::vector<Frame>& frames) {
  std::vector<BaseFrameView> v;
  for (const Frame& f : frames)
    v.push_back({f.rings, f.columns, f.xyz.data(), nullptr, f.T_world_sensor});
  return v;
}

// Every cell of a frame in the world frame, moved by `error` (NaN cells stay NaN queries).
inline void add_frame_queries(const Frame& f, const Eigen::Isometry3d& error,
                              std::vector<double>& q) {
  const Eigen::Isometry3d T = error * f.T_world_sensor;
  for (size_t c = 0; c < f.xyz.size() / 3; ++c) {
    const Eigen::Vector3d p = T * Eigen::Vector3d(f.xyz[3 * c], f.xyz[3 * c + 1], f.xyz[3 * c + 2]);
    q.insert(q.end(), {p.x(), p.y(), p.z()});
  }
}

// Points within `radius_m` of each base origin (inside the sensor's blind zone), and non-finite.
inline void add_special_queries(const std::vector<Frame>& bases, double radius_m, int per_base,
                                std::mt19937& rng, std::vector<double>& q) {
  std::uniform_real_distribution<double> u(-1, 1);
  for (const Frame& b : bases)
    for (int i = 0; i < per_base; ++i) {
      const Eigen::Vector3d p =
          b.T_world_sensor * (radius_m * Eigen::Vector3d(u(rng), u(rng), u(rng)));
      q.insert(q.end(), {p.x(), p.y(), p.z()});
    }
  q.insert(q.end(), {NAN, 0, 0, 1, INFINITY, 2, 0, 0, -INFINITY, NAN, NAN, NAN});
}

// Every k-th query only, to keep the oracle's time short.
inline std::vector<double> subsample(const std::vector<double>& q, size_t step) {
  std::vector<double> s;
  for (size_t i = 0; i < q.size() / 3; i += step)
    s.insert(s.end(), q.begin() + 3 * i, q.begin() + 3 * i + 3);
  return s;
}

inline void expect_same(const QueryResult& a, const QueryResult& b, const char* what) {
  ASSERT_EQ(a.n, b.n) << what;
  ASSERT_EQ(a.k, b.k) << what;
  size_t bad = 0;
  for (size_t i = 0; i < a.sq_dist_m2.size(); ++i) {
    const bool same = a.found[i] == b.found[i] && a.base[i] == b.base[i] &&
                      a.index[i] == b.index[i] &&
                      (a.sq_dist_m2[i] == b.sq_dist_m2[i] ||
                       (std::isinf(a.sq_dist_m2[i]) && std::isinf(b.sq_dist_m2[i])));
    if (!same && bad++ < 5)
      ADD_FAILURE() << what << ": query " << i / a.k << " slot " << i % a.k << ": exact ("
                    << a.sq_dist_m2[i] << ", " << a.base[i] << ", " << a.index[i] << ") vs oracle ("
                    << b.sq_dist_m2[i] << ", " << b.base[i] << ", " << b.index[i] << ")";
  }
  EXPECT_EQ(bad, 0u) << what;
}

inline QueryOptions options(int k, double max_distance_m) {
  QueryOptions opt;
  opt.k = k;
  opt.max_distance_m = max_distance_m;
  return opt;
}

}  // namespace nn_scenes
