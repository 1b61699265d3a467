// Organized frames ray-cast in the simulator's scenes from a given pose (a 16-ring sensor with
// the RS-16's elevations spread, no motion within the sweep): known poses for ICP, cache and
// odometry tests.
#pragma once

#include <cmath>
#include <limits>

#include "lidarnn/frame/frame.hpp"
#include "lidarnn/sim/scene.hpp"

namespace lidarnn_test {

inline lidarnn::Frame organized_scan(const lidarnn::sim::Scene& scene,
                                     const Eigen::Isometry3d& T_world_sensor, int columns = 900,
                                     int64_t stamp_ns = 1'000'000'000, int64_t index = 0) {
  constexpr double kPi = 3.14159265358979323846;
  lidarnn::Frame f;
  f.rings = 16;
  f.columns = columns;
  f.index = index;
  f.stamp_ns = stamp_ns;
  f.end_stamp_ns = stamp_ns + 99'000'000;
  f.first.resize(f.cells());
  for (int r = 0; r < f.rings; ++r) {
    const double w = (-15.0 + 2.0 * r) * kPi / 180.0;
    for (int c = 0; c < columns; ++c) {
      const double a = 2 * kPi * (c + 0.5) / columns;
      const Eigen::Vector3d d(std::cos(w) * std::cos(a), -std::cos(w) * std::sin(a), std::sin(w));
      const auto hit =
          scene.raycast(T_world_sensor.translation(), T_world_sensor.linear() * d, 100);
      const size_t cell = size_t(r) * columns + c;
      f.first.stamp_ns[cell] = stamp_ns + int64_t(1e8 * c / columns);
      f.first.azimuth_cdeg[cell] = static_cast<uint16_t>(36000.0 * c / columns);
      if (hit.count == 0 || hit.first.range_m < 0.4) continue;
      const Eigen::Vector3d p = hit.first.range_m * d;
      f.first.valid[cell] = 1;
      for (int k = 0; k < 3; ++k) f.first.xyz_m[3 * cell + k] = static_cast<float>(p[k]);
    }
  }
  return f;
}

inline Eigen::Isometry3d pose_xyz_yaw(double x, double y, double z, double yaw_deg,
                                      double pitch_deg = 0, double roll_deg = 0) {
  constexpr double d = 3.14159265358979323846 / 180.0;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(yaw_deg * d, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch_deg * d, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll_deg * d, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}

}  // namespace lidarnn_test
