// What a decoder hands to the frame assembler: one firing sequence (all lasers fired once), with
// one or two returns. Keeping this the only contract between decoders and frames is what lets a
// new sensor be a new file.
#pragma once

#include <cstdint>

namespace lidarnn {

inline constexpr int kMaxChannels = 128;

struct Firing {
  int64_t stamp_ns = 0;       ///< time of the firing's first laser
  uint16_t azimuth_cdeg = 0;  ///< encoder azimuth of the first laser, 0..35999
  uint8_t returns = 1;        ///< 1 or 2
  uint16_t channels = 0;
  uint16_t raw[2][kMaxChannels];  ///< raw distance per return and channel (0 = none)
  uint8_t intensity[2][kMaxChannels];
  uint16_t slot_azimuth_cdeg[kMaxChannels];  ///< interpolated encoder azimuth per channel
  int32_t dt_ns[kMaxChannels];               ///< channel's time after stamp_ns
};

}  // namespace lidarnn
