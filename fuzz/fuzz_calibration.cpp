// The calibration parsers: RoboSense angle.csv (16 and 32 channels) and Velodyne YAML (yaml-cpp
// underneath; its own exceptions must surface as lidarnn::Error).
#include <cstdint>

#include "fuzz_util.hpp"
#include "lidarnn/error.hpp"
#include "lidarnn/sensors/calibration.hpp"
#include "lidarnn/sensors/velodyne/velodyne_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string path = lidarnn_fuzz::as_file(data + 1, size - 1, ".cal");
  try {
    switch (data[0] % 4) {
      case 0:
        (void)lidarnn::read_angle_csv(path, 16);
        break;
      case 1:
        (void)lidarnn::read_angle_csv(path, 32);
        break;
      case 2:
        (void)lidarnn::velodyne::read_velodyne_yaml(path, 16);
        break;
      default:
        (void)lidarnn::velodyne::read_velodyne_yaml(path, 32);
        break;
    }
  } catch (const lidarnn::Error&) {
  }
  return 0;
}
