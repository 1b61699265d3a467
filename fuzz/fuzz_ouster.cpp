// Ouster lidar packets through the decoder and its frame builder. Input: byte 0 picks the
// profile, byte 1 the beams (16 / 32 / 64 / 128), byte 2 the columns per packet (8 / 16 / 32 /
// 64) and columns per frame (512 / 1024 / 2048), byte 3 the time source and the column window;
// then records of [u16 length][payload] (little endian). Every frame is checked: a valid cell
// is finite, within its range, and lies in a column a packet reached.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>

#include "fuzz_util.hpp"
#include "lidarnn/error.hpp"
#include "lidarnn/sensors/ouster/ouster.hpp"

namespace {

const char* const kProfiles[] = {"LEGACY", "RNG19_RFL8_SIG16_NIR16", "RNG19_RFL8_SIG16_NIR16_DUAL",
                                 "RNG15_RFL8_NIR8", "FUSA_RNG15_RFL8_NIR8_DUAL"};

// Metadata of a made-up sensor of that shape: beams spread over +-22.5 deg, shifts of +-12
std::string metadata(int profile, int beams, int per_packet, int columns, bool window) {
  std::string alt, az, shift;
  for (int b = 0; b < beams; ++b) {
    const char* sep = b ? ", " : "";
    alt += sep + std::to_string(22.5 - 45.0 * b / (beams - 1));
    az += sep + std::to_string(b % 4 == 0 ? 4.2 : -1.4);
    shift += sep + std::to_string(b % 4 == 0 ? 12 : -12 + b % 3);
  }
  const std::string win = window ? "[100, " + std::to_string(columns / 2) + "]"
                                 : "[0, " + std::to_string(columns - 1) + "]";
  return "{\"beam_altitude_angles\": [" + alt + "], \"beam_azimuth_angles\": [" + az +
         "], \"lidar_origin_to_beam_origin_mm\": 15.8, \"lidar_to_sensor_transform\": "
         "[-1,0,0,0, 0,-1,0,0, 0,0,1,36.18, 0,0,0,1], \"data_format\": {\"pixels_per_column\": " +
         std::to_string(beams) + ", \"columns_per_frame\": " + std::to_string(columns) +
         ", \"columns_per_packet\": " + std::to_string(per_packet) + ", \"pixel_shift_by_row\": [" +
         shift + "], \"column_window\": " + win + ", \"udp_profile_lidar\": \"" +
         kProfiles[profile] + "\"}}";
}

// One decoder per shape, made once: its geometry is the costly part.
lidarnn::OusterDecoder& decoder(int key, const std::string& text, lidarnn::DecoderOptions opt) {
  static std::map<int, std::unique_ptr<lidarnn::OusterDecoder>> made;
  auto& d = made[key];
  if (!d) {
    opt.metadata = lidarnn_fuzz::as_file(reinterpret_cast<const uint8_t*>(text.data()), text.size(),
                                         ".ouster.json");
    d = std::make_unique<lidarnn::OusterDecoder>(opt);
  }
  return *d;
}

void check(const lidarnn::Frame& f) {
  for (const lidarnn::ReturnGrid* g : {&f.first, f.second ? &*f.second : nullptr}) {
    if (!g) continue;
    for (size_t c = 0; c < g->valid.size(); ++c) {
      if (!g->valid[c]) continue;
      const float* p = &g->xyz_m[3 * c];
      const double r = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
      if (!std::isfinite(r) || g->azimuth_cdeg[c] == lidarnn::kNoAzimuth || g->range_mm[c] == 0 ||
          std::abs(r - g->range_mm[c] / 1000.0) > 0.2)
        std::abort();  // a point that its column and range do not explain: a finding
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 4) return 0;
  const int profile = data[0] % 5, beams = 16 << (data[1] % 4), per_packet = 8 << (data[2] % 4);
  const int columns = 512 << ((data[2] >> 2) % 3);
  const bool capture_time = data[3] & 1, window = data[3] & 2;
  const int key =
      (((profile * 4 + data[1] % 4) * 4 + data[2] % 4) * 3 + (data[2] >> 2) % 3) * 2 + window;
  lidarnn::DecoderOptions opt;
  opt.time_source = capture_time ? "capture" : "sensor";
  lidarnn::OusterDecoder& dec =
      decoder(key * 2 + capture_time, metadata(profile, beams, per_packet, columns, window), opt);
  lidarnn::AssemblerConfig cfg;
  cfg.sensor = "ouster";
  auto frames = dec.make_frame_builder(cfg);
  size_t pos = 4;
  int64_t n = 0;
  while (pos + 2 <= size) {
    size_t len = size_t(data[pos] | (data[pos + 1] << 8));
    pos += 2;
    if (len > size - pos) len = size - pos;
    lidarnn::Packet p;
    p.data = data + pos;
    p.size = len;
    p.capture_ns = ++n * 1000;
    pos += len;
    (void)dec.feed(p, *frames);
    while (frames->has_frame()) check(frames->pop());
  }
  frames->finish();
  while (frames->has_frame()) check(frames->pop());
  return 0;
}
