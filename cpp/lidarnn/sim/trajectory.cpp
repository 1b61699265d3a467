#include "lidarnn/sim/trajectory.hpp"

#include <cmath>

namespace lidarnn::sim {

Eigen::Isometry3d Trajectory::T_world_sensor(double t_s) const {
  constexpr double kDeg = M_PI / 180.0;
  const double yaw0 = start_yaw_deg * kDeg, w = yaw_rate_dps * kDeg;
  const double half = 0.5 * w * t_s;
  // Chord of the circular arc: length v t sinc(w t / 2), direction yaw0 + w t / 2. Exact, and
  // well-conditioned as the yaw rate goes to zero (straight line).
  const double sinc = std::abs(half) < 1e-6 ? 1.0 - half * half / 6.0 : std::sin(half) / half;
  const double chord_m = speed_mps * t_s * sinc;
  const double pitch = wobble_pitch_deg * kDeg * std::sin(2 * M_PI * wobble_pitch_hz * t_s);
  const double roll = wobble_roll_deg * kDeg * std::sin(2 * M_PI * wobble_roll_hz * t_s);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(yaw0 + 2 * half, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(start_xy_m.x() + chord_m * std::cos(yaw0 + half),
                                    start_xy_m.y() + chord_m * std::sin(yaw0 + half), height_m);
  return T;
}

Trajectory drive_trajectory(double speed_mps, double yaw_rate_dps, double wobble_deg) {
  Trajectory t;
  t.speed_mps = speed_mps;
  t.yaw_rate_dps = yaw_rate_dps;
  t.wobble_pitch_deg = wobble_deg;
  t.wobble_roll_deg = wobble_deg;
  return t;
}

}  // namespace lidarnn::sim
