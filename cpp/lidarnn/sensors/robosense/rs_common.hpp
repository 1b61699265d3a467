// Pieces every RoboSense mechanical LiDAR shares (spec §1-§3): byte order, the MSOP header
// fields, the block layout, the azimuth interpolation rule of rs_driver and the rate estimate
// before any DIFOP. The RS-16 and Helios decoders use them (an RS-32 would too).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

namespace lidarnn::robosense {

inline constexpr size_t kPacketBytes = 1248;  // MSOP and DIFOP payload
inline constexpr size_t kHeaderBytes = 42;    // MSOP header before the first block
inline constexpr size_t kBlockBytes = 100;
inline constexpr int kBlocks = 12;
inline constexpr int kSlots = 32;
inline constexpr int kMaxBlockStepCdeg = 100;  // larger block jumps: FOV blind zones (rs_driver)
inline constexpr uint8_t kDifopMagic[8] = {0xA5, 0xFF, 0x00, 0x5A, 0x11, 0x11, 0x55, 0x55};

inline uint16_t be16(const uint8_t* p) { return static_cast<uint16_t>((p[0] << 8) | p[1]); }
inline uint32_t be24(const uint8_t* p) {
  return (uint32_t{p[0]} << 16) | (uint32_t{p[1]} << 8) | p[2];
}

bool is_difop(const uint8_t* data, size_t size);

/// MSOP "YMD" time stamp (offset 20, 10 bytes) as UTC ns; nullopt if a field is out of range
/// (unsynchronised units send such stamps: the caller falls back to capture time).
std::optional<int64_t> ymd_time_ns(const uint8_t* p);

/// Helios / RS-32 / RS-80/128 time stamp (10 bytes): 6-byte BE Unix seconds + 4-byte BE
/// microseconds, as ns; nullopt if the microseconds are out of range (>= 1e6).
std::optional<int64_t> unix_time_ns(const uint8_t* p);

/// DIFOP angle with a sign byte (0x00 +, 0x01 -) and a BE u16 magnitude in 0.01 deg (Helios,
/// RS-32 uses 0.001 deg units); nullopt if the sign byte is neither.
std::optional<int> signed_angle_units(const uint8_t* p);

/// Temperature at offsets 38-39, deg C (sign-magnitude, 1/16 deg).
double temperature_c(const uint8_t* p38);

/// Days since 1970-01-01 of a civil date (proleptic Gregorian), no time zone involved.
int64_t days_from_civil(int64_t y, unsigned m, unsigned d);

/// Packet time: the sensor clock `sensor_ns` (what the decoder parsed from the header), unless
/// the user chose capture time or the clock is invalid; `fell_back` says the latter happened.
inline int64_t packet_stamp_ns(std::optional<int64_t> sensor_ns, int64_t capture_ns,
                               bool use_capture, bool& fell_back) {
  fell_back = !use_capture && !sensor_ns;
  return use_capture || !sensor_ns ? capture_ns : *sensor_ns;
}

/// rs_driver's nominal azimuth step of one firing, 0.01 deg: round(36000 * rps * firing_us),
/// rps = rpm div 60 (integer, as rs_driver; 0 -> 10).
int nominal_firing_step_cdeg(double rpm, double firing_us);

/// Packet period and block azimuth step seen in the first data packets: the rpm and the return
/// mode before any DIFOP says them (dual-return packets come twice as often).
class RateEstimator {
 public:
  void observe(const uint8_t* msop, int64_t stamp_ns);
  bool has_period() const { return !packet_dt_ns_.empty(); }
  bool has_step() const { return !block_step_cdeg_.empty(); }
  int64_t median_period_ns() const;
  int median_block_step_cdeg() const;
  /// rpm from the median block step, one block lasting block_us, snapped to 300 / 600 / 1200.
  double rpm(double block_us) const;

 private:
  int64_t last_stamp_ns_ = 0;
  std::vector<int64_t> packet_dt_ns_;
  std::vector<int> block_step_cdeg_;
};

}  // namespace lidarnn::robosense
