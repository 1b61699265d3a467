// Ground-truth sensor motion for the simulator: a closed-form trajectory (constant speed and yaw
// rate on flat ground, optional pitch/roll wobble), so every pose is exact and continuous in time.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace lidarnn::sim {

struct Trajectory {
  Eigen::Vector2d start_xy_m = Eigen::Vector2d::Zero();
  double start_yaw_deg = 0;  ///< heading of the sensor x axis, counter-clockwise from world x
  double height_m = 1.8;     ///< sensor origin above the ground
  double speed_mps = 0;      ///< along the heading
  double yaw_rate_dps = 0;   ///< counter-clockwise seen from above
  double wobble_pitch_deg = 0, wobble_roll_deg = 0;  ///< amplitudes of a sinusoidal sway
  double wobble_pitch_hz = 0.7, wobble_roll_hz = 1.1;

  /// Pose of the sensor frame in the world at t_s seconds after the start:
  /// R = Rz(yaw) * Ry(pitch) * Rx(roll), translation on the arc of the planar motion.
  Eigen::Isometry3d T_world_sensor(double t_s) const;
};

/// The simulators' drive: from the origin along +x at constant speed and yaw rate, pitch and roll
/// swaying with amplitude wobble_deg; t = 0 at the sensor's first firing.
Trajectory drive_trajectory(double speed_mps, double yaw_rate_dps, double wobble_deg);

}  // namespace lidarnn::sim
