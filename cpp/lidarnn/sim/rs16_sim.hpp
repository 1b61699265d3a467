// Built-in data source: a RoboSense RS-16 that ray-casts a Scene while moving along a Trajectory
// and emits real MSOP + DIFOP payload bytes (shared/specs/robosense_protocols.md §2, §3, §7),
// plus per-point and per-frame ground truth.
//
// Each slot's ray is cast along the azimuth a decoder will compute for it (spec §2.6, including
// rs_driver's trunc), from the lens position at the slot's own time (spec §2.7) and with the
// vertical angle as the DIFOP carries it (0.0001 deg), so a decoder following the spec recovers
// every point to within half the distance quantum (plus noise_m when set).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "lidarnn/sim/trajectory.hpp"
#include "lidarnn/source/source.hpp"

namespace lidarnn::sim {

inline constexpr size_t kRs16PayloadBytes = 1248;
inline constexpr int64_t kRs16FiringNs = 55500;  // one firing sequence of 16 lasers
inline constexpr int64_t kRs16ChannelNs = 2800;  // laser c fires c * 2.8 us into it
inline constexpr uint16_t kRs16MsopPort = 6699, kRs16DifopPort = 7788;

struct Rs16SimOptions {
  double rpm = 600;                      ///< motor speed, 60..1200; MOT_SPD carries int(rpm)
  bool dual = false;                     ///< dual return (first, second) instead of strongest
  int frames = 10;                       ///< full revolutions after the first 0 deg crossing
  double distance_resolution_m = 0.005;  ///< 0.01 also flags 1 cm firmware in DIFOP TOP_FRM
  /// Channel c0..c15 elevations (ros_rslidar factory angle.csv); c0-c7 must be <= 0, c8-c15 >= 0
  /// because the RS-16 DIFOP stores magnitudes only.
  std::vector<double> vertical_deg = {-14.9994, -12.9766, -10.9894, -8.9750, -6.9734, -4.9900,
                                      -2.9946,  -0.9918,  14.9860,  12.9630, 10.9756, 8.9960,
                                      6.9945,   5.0113,   2.9803,   1.0133};
  double rx_m = 0.03825;                   ///< lens centre off the rotation axis
  double noise_m = 0;                      ///< sigma of Gaussian range noise (seeded)
  uint32_t seed = 1;                       ///< scene layout and noise
  int64_t start_ns = 1700000000000000000;  ///< UTC of the first firing
  double difop_period_s = 1.0;
  bool difop_first = true;  ///< a DIFOP before the first MSOP (else the first after one period)
  double speed_mps = 5;
  double yaw_rate_dps = 0;
  std::string scene = "street";
  double max_range_m = 200;  ///< inclusive range gate: raw = 0 outside [min, max]
  double min_range_m = 0.4;
  double start_azimuth_deg = 0;    ///< motor angle at start_ns
  double wobble_deg = 0;           ///< pitch and roll sway amplitude of the trajectory
  bool pose_every_packet = false;  ///< ground truth at every MSOP stamp too
  double temperature_c = 35.5;     ///< MSOP header temperature
};

struct SimPoint {
  int64_t stamp_ns;       ///< firing time of this laser (spec §2.7)
  uint16_t azimuth_cdeg;  ///< slot azimuth alpha_s exactly as the decoder computes it, 0..35999
  uint8_t channel;
  uint8_t ret;     ///< 0, or 1 for the second return in dual mode
  double range_m;  ///< true range from the lens before noise and quantisation
  uint16_t raw;    ///< distance as written in the packet (never 0 here)
  uint8_t intensity;
  /// True point in the sensor frame at stamp_ns (spec §5.1 with the true range):
  /// x = r cos w cos a + RX cos a, y = -r cos w sin a - RX sin a, z = r sin w.
  double xyz_m[3];
  int64_t packet;  ///< index into SimOutput::records
  int block;       ///< 0..11
  int slot;        ///< 0..31
};

struct SimOutput {
  /// In time order: MSOP 6699 -> 6699, DIFOP 7788 -> 7788; stamps = sensor time of the first
  /// firing (MSOP) or of sending (DIFOP).
  std::vector<PcapRecord> records;
  std::vector<SimPoint> points;  ///< every slot that has a return
  /// T_world_sensor at every frame start (motor crossing 0 deg; frames + 1 entries: the start and
  /// end of each complete revolution), and at every MSOP stamp if pose_every_packet; time order.
  std::vector<std::pair<int64_t, Eigen::Isometry3d>> poses;
};

/// Throws lidarnn::Error on inconsistent options (angles, rpm, ranges, frames, scene name).
SimOutput simulate_rs16(const Rs16SimOptions& opt);

/// The trajectory simulate_rs16 uses: from the origin along +x, t = 0 at start_ns.
Trajectory rs16_trajectory(const Rs16SimOptions& opt);

/// TUM trajectory file, one line per pose: `t_s tx ty tz qx qy qz qw`, 9 decimals.
/// Throws lidarnn::Error if the file cannot be written.
void write_tum(const std::string& path,
               const std::vector<std::pair<int64_t, Eigen::Isometry3d>>& poses);

// ---- Building blocks (also used by tests and other generators) ----

struct Rs16Block {
  uint16_t azimuth_cdeg = 0;
  std::array<uint16_t, 32> raw{};
  std::array<uint8_t, 32> intensity{};
};

/// One MSOP payload (1248 bytes); stamp_ns = UTC of the first firing.
std::vector<uint8_t> make_rs16_msop(const std::array<Rs16Block, 12>& blocks, int64_t stamp_ns,
                                    double temperature_c);

/// One DIFOP payload (1248 bytes) describing `opt`; stamp_ns = its UTC time field.
std::vector<uint8_t> make_rs16_difop(const Rs16SimOptions& opt, int64_t stamp_ns);

/// The decoder's nominal azimuth step per firing D = round(36000 * rps * 55.5e-6), rps = int(rpm)
/// div 60 (0 -> 10), spec §2.5.
int rs16_azimuth_step_cdeg(double rpm);

/// Slot azimuth alpha_s (spec §2.6, wrapped to 0..35999) from the packet's 12 block azimuths.
uint16_t rs16_slot_azimuth_cdeg(const std::array<uint16_t, 12>& block_azimuth_cdeg, int block,
                                int slot, bool dual, int step_cdeg);

}  // namespace lidarnn::sim
