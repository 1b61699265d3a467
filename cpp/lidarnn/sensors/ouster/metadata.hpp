// Ouster sensor metadata: the JSON a sensor serves (and ouster-sdk saves beside a capture), read
// into what the decoder needs. Two layouts exist: the current one (fw 2.4+ / sdk 0.11+: objects
// `beam_intrinsics`, `lidar_data_format`, `lidar_intrinsics`, `config_params`, `sensor_info`)
// and the older flat one (`beam_altitude_angles`, `data_format`, ... at the top level).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace lidarnn::ouster {

/// The lidar packet profiles decoded (`udp_profile_lidar`).
enum class Profile {
  kLegacy,
  kRng19Rfl8Sig16Nir16,
  kRng19Rfl8Sig16Nir16Dual,
  kRng15Rfl8Nir8,
  kFusaRng15Rfl8Nir8Dual,
};

/// Where each field sits in a packet of one profile (offsets in bytes).
struct Layout {
  int packet_header = 0, column_header = 0, column_footer = 0, packet_footer = 0;
  int pixel_bytes = 0;
  int returns = 1;
  bool legacy = false;  ///< frame id in each column header, status a 32-bit column footer
  bool fusa = false;    ///< FUSA header: 8-bit packet type, 32-bit frame id at byte 4
  int range_bytes = 4;  ///< 4: little-endian 32-bit word, 2: 16-bit
  uint32_t range_mask = 0;
  int range_scale = 1;  ///< millimetres per unit (8 for the 15-bit ranges)
  int range_at[2] = {0, -1}, reflectivity_at[2] = {4, -1}, signal_at[2] = {-1, -1};
  int near_ir_at = -1, near_ir_bytes = 2, near_ir_scale = 1;

  int column_bytes(int pixels) const {
    return column_header + pixels * pixel_bytes + column_footer;
  }
  int packet_bytes(int pixels, int columns) const {
    return packet_header + columns * column_bytes(pixels) + packet_footer;
  }
};

const Layout& layout_of(Profile p);
/// Throws lidarnn::Error naming the profile and the ones decoded if `name` is not one of them.
Profile profile_from_name(const std::string& name, const std::string& where);
const char* profile_name(Profile p);

struct Metadata {
  std::string path;  ///< the file read (for messages)
  std::string prod_line, serial, firmware;
  std::vector<double> beam_altitude_deg, beam_azimuth_deg;  ///< per beam (beam 0 on top)
  std::vector<int> pixel_shift_by_row;
  std::array<double, 16> beam_to_lidar_transform{};    ///< row-major 4 x 4, mm
  double lidar_origin_to_beam_origin_mm = 0;           ///< beam_to_lidar_transform[3]
  std::array<double, 16> lidar_to_sensor_transform{};  ///< row-major 4 x 4, mm
  int columns_per_frame = 0, columns_per_packet = 0, pixels_per_column = 0;
  std::array<int, 2> column_window{};  ///< first, last measurement id inside the window
  std::string udp_profile_lidar = "LEGACY";
  Profile profile = Profile::kLegacy;
  int udp_port_lidar = 7502, udp_port_imu = 7503;
  std::string lidar_mode;

  int beams() const { return pixels_per_column; }
  int packet_bytes() const {
    return layout_of(profile).packet_bytes(pixels_per_column, columns_per_packet);
  }
};

/// Reads and checks a metadata file. Throws lidarnn::Error naming the file and the field for a
/// file that is not JSON, not Ouster metadata, or lacks or has a bad field.
Metadata read_metadata(const std::string& path);
/// The same from text in memory (`name` for messages).
Metadata parse_metadata(const std::string& text, const std::string& name);
/// True if the text is a JSON object with Ouster's beam angles (either layout): what tells an
/// Ouster metadata file beside a capture from any other JSON there.
bool looks_like_metadata(const std::string& text);

/// Bytes of an IMU packet (legacy and every profile so far): what the IMU port sends.
inline constexpr size_t kImuPacketBytes = 48;

}  // namespace lidarnn::ouster
