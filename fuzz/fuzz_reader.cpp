// Packets -> decoder -> frames for every sensor (and auto-detection): the untrusted path of a
// LiDAR front end. Input: byte 0 picks the sensor, byte 1 the split azimuth; then records of
// [u16 destination port][u16 length][payload] (little endian) until the input ends.
#include <cstdint>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/reader/reader.hpp"
#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/source/queue_source.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 2) return 0;
  const auto& reg = lidarnn::sensor_registry();
  std::vector<std::string> names = {"auto"};
  for (const auto& e : reg) names.push_back(e.name);
  lidarnn::ReaderOptions opt;
  opt.sensor = names[data[0] % names.size()];
  opt.split_deg = (data[1] % 8) * 45.0;
  opt.calibration_wait_packets = 50;  // reach the default-calibration path too
  size_t pos = 2;
  auto pull = [&](lidarnn::FedPacket& p) {
    if (pos + 4 > size) return false;
    const uint16_t port = uint16_t(data[pos] | (data[pos + 1] << 8));
    size_t len = size_t(data[pos + 2] | (data[pos + 3] << 8));
    pos += 4;
    if (len > size - pos) len = size - pos;
    p.payload.assign(data + pos, data + pos + len);
    p.dst_port = port;
    p.capture_ns = int64_t(pos) * 1000;
    pos += len;
    return true;
  };
  try {
    lidarnn::Reader reader(lidarnn::make_fed_source(pull, "fuzz"), opt);
    int64_t points = 0;
    while (auto f = reader.next()) points += f->valid_points();
    (void)reader.stats();
    (void)points;
  } catch (const lidarnn::Error&) {
    // a clear error is a valid answer to bad input
  }
  return 0;
}
