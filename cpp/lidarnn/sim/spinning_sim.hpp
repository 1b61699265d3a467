// Built-in data source for unorganized point-cloud sequences: a generic spinning LiDAR (any beam
// table, columns per revolution and firing offsets) that ray-casts a Scene while moving along the
// simulators' Trajectory, and returns per-frame clouds with exact poses.
//
// Geometry (sensor frame x forward, y left, z up; the head turns clockwise seen from above, as
// Velodyne's): a ray at azimuth a and elevation w points along
// (cos w cos a, -cos w sin a, sin w), so atan2(y, x) falls as the head turns. Column c of frame k
// starts at start_ns + (k C + c) T / C (T = one revolution); laser l fires at that column time plus
// firing_offset_ns[l], at the motor azimuth of its own firing time. A frame starts at the back of
// the sensor: the motor passes 180 deg midway between a frame's last firing and the next frame's
// first, so every laser's sweep runs from just past the back (atan2 ~ +pi) round to just before
// it (~ -pi), one wrap per laser.
// Each point is the true hit in the sensor frame AT ITS OWN FIRING TIME, so a moving sensor's
// cloud is skewed exactly as a real one is.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "lidarnn/sim/trajectory.hpp"

namespace lidarnn::sim {

struct SpinningSimOptions {
  /// "vlp16", "hdl32", "hdl64", "os128", or "custom" (then vertical_deg is required). A preset
  /// sets vertical_deg, firing_offset_ns and columns where those are left empty / 0.
  std::string beams = "hdl64";
  std::vector<double> vertical_deg;       ///< elevation per laser, in LASER (id) order
  std::vector<int64_t> firing_offset_ns;  ///< per laser, after its column's start; custom: all 0
  int columns = 0;                        ///< per revolution; 0: the preset's (custom: 2048)
  double rpm = 600;
  int first_frame = 0;  ///< simulate frames [first_frame, first_frame + frames) of the drive
  int frames = 10;
  double speed_mps = 5;
  double yaw_rate_dps = 0;
  double wobble_deg = 0;  ///< pitch and roll sway amplitude of the trajectory
  std::string scene = "street";
  uint32_t seed = 1;         ///< scene layout and noise
  double noise_m = 0;        ///< sigma of Gaussian range noise, a pure function of (seed, ray)
  double min_range_m = 0.4;  ///< inclusive range gate on the measured range
  double max_range_m = 120;
  int64_t start_ns = 1700000000000000000;  ///< UTC of frame 0's first column
  /// Point order within a frame: "firing" (column by column, in firing order within a column, as
  /// the ROS velodyne driver publishes), "laser" (laser id after laser id, each one's sweep in
  /// time order), "elevation" (like "laser", highest beam first).
  std::string order = "firing";
  int threads = 0;  ///< ray-casting threads; 0: every hardware thread
};

/// A beam table resolved from the options (preset defaults filled in).
struct SpinningBeams {
  std::string name;                       ///< the preset, or "custom"
  std::vector<double> vertical_deg;       ///< laser order
  std::vector<int64_t> firing_offset_ns;  ///< laser order
  std::vector<uint16_t> ring;  ///< per laser: elevation rank, 0 = lowest (velodyne_pointcloud)
  int columns = 0;
};

/// One revolution's points (those with a return inside the range gate), in the options' order.
struct SpinningFrame {
  int64_t start_ns = 0;  ///< the frame's first firing
  int64_t end_ns = 0;    ///< its last firing
  Eigen::Isometry3d T_world_sensor_start = Eigen::Isometry3d::Identity();  ///< at start_ns
  Eigen::Isometry3d T_world_sensor_end = Eigen::Isometry3d::Identity();    ///< at end_ns
  std::vector<float> xyz_m;        ///< (N, 3) row-major, sensor frame at stamp_ns
  std::vector<uint8_t> intensity;  ///< the strongest echo's reflectivity, 0..255
  std::vector<uint16_t> ring;      ///< elevation rank of the laser (0 = lowest)
  std::vector<uint16_t> laser;     ///< laser id: index into vertical_deg
  std::vector<uint32_t> column;    ///< 0..columns-1 within the frame
  std::vector<int64_t> stamp_ns;   ///< firing time
};

struct SpinningOutput {
  SpinningBeams beams;
  std::vector<SpinningFrame> frames;
};

/// The beam table the options describe. Throws lidarnn::Error on an unknown preset, a bad table
/// (angles outside (-90, 90), offsets outside [0, column period)), or bad columns.
SpinningBeams spinning_beams(const SpinningSimOptions& opt);

/// Throws lidarnn::Error naming the first inconsistent option (beams as spinning_beams, rpm,
/// frames, ranges, noise, order, scene name).
SpinningOutput simulate_spinning(const SpinningSimOptions& opt);

/// The drive simulate_spinning uses (t = 0 at start_ns): T_world_sensor at any stamp_ns is
/// spinning_trajectory(opt).T_world_sensor((stamp_ns - opt.start_ns) * 1e-9).
Trajectory spinning_trajectory(const SpinningSimOptions& opt);

/// Presets known to spinning_beams.
inline constexpr const char* kSpinningPresets[] = {"vlp16", "hdl32", "hdl64", "os128"};

}  // namespace lidarnn::sim
