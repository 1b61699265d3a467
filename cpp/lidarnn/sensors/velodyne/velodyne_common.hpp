// What every Velodyne data packet shares (spec §10.1): the 1206-byte layout, little-endian
// fields, the 512-byte position packet, the hour-relative time stamp and the ROS/nebula
// calibration YAML. The decoders of VLP-16, HDL-32E and VLP-32C (velodyne.hpp) build on it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "lidarnn/sensors/calibration.hpp"

namespace lidarnn::velodyne {

inline constexpr size_t kPacketBytes = 1206;   // 12 blocks, time stamp, return mode, product
inline constexpr size_t kPositionBytes = 512;  // GPS/PPS packet on UDP 8308
inline constexpr size_t kBlockBytes = 100;
inline constexpr int kBlocks = 12;
inline constexpr int kSlots = 32;  // 3-byte records per block
inline constexpr size_t kStampOffset = 1200;
inline constexpr size_t kModeOffset = 1204;
inline constexpr size_t kProductOffset = 1205;
inline constexpr uint8_t kModeStrongest = 0x37, kModeLast = 0x38, kModeDual = 0x39;
inline constexpr uint8_t kProductHdl32e = 0x21, kProductVlp16 = 0x22, kProductVlp32c = 0x28;
inline constexpr int kDataPort = 2368, kPositionPort = 8308;

inline uint16_t le16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
inline uint32_t le32(const uint8_t* p) {
  return uint32_t{p[0]} | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
}
inline bool block_flag_ok(const uint8_t* block) { return block[0] == 0xFF && block[1] == 0xEE; }

/// A well-formed data packet: 1206 bytes and FF EE at the start of every block.
bool is_data_packet(const uint8_t* data, size_t size);

/// How the 32 slots of a block are laid out, read from the distances alone (the product byte
/// 0x21 is shared by the HDL-32E and old VLP-16 firmware): +1 = 16 lasers fired twice (VLP-16:
/// slot s and s+16 are one laser 55 us apart, as alike as one slot in consecutive blocks);
/// -1 = 32 lasers fired once (slot s and s+16 are different lasers); 0 = too few returns.
int firing_layout(const uint8_t* data);

/// Packet time: `us_past_hour` (offset 1200) placed in the UTC hour nearest `capture_ns`, so
/// an hour rollover between the two clocks moves it by an hour, not back in time; without a
/// capture clock (capture_ns 0: raw payload files) the time past the hour itself, in an
/// unknown hour (stamps from 0 to 3600 s, rising, never the -934 s a 1970 hour gave). nullopt
/// if the field exceeds one hour.
std::optional<int64_t> hour_stamp_ns(uint32_t us_past_hour, int64_t capture_ns);

/// ROS velodyne_pointcloud / nebula calibration YAML: `lasers` with laser_id, vert_correction,
/// rot_correction (radians), optional `distance_resolution` (m, 0 = not given). The converter
/// has no term for dist_correction* / vert_offset_correction / horiz_offset_correction: lasers
/// with a nonzero one are counted in `offsets_ignored`. A file for more lasers than `channels`
/// (its num_lasers, else its entries with nonzero corrections) or for fewer is an error naming
/// both counts and `model`. Throws lidarnn::Error naming the file.
struct YamlCalibration {
  Calibration cal;
  int offsets_ignored = 0;
};
YamlCalibration read_velodyne_yaml(const std::string& path, int channels,
                                   const std::string& model = "sensor");

}  // namespace lidarnn::velodyne
