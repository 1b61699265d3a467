#include "lidarnn/error.hpp"
#include "lidarnn/frame/assembler.hpp"
#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/sensors/ouster/ouster.hpp"
#include "lidarnn/sensors/robosense/helios.hpp"
#include "lidarnn/sensors/robosense/rs16.hpp"
#include "lidarnn/sensors/velodyne/velodyne.hpp"

namespace lidarnn {

// One line per sensor. Order matters for auto-detection only where magics overlap.
const std::vector<SensorEntry>& sensor_registry() {
  static const std::vector<SensorEntry> entries = {
      rs16_sensor_entry(),
      helios_sensor_entry(),  // before the forced Helios models: auto takes the first match
      helios16p_sensor_entry(), helios5515_sensor_entry(), vlp16_sensor_entry(),
      hdl32e_sensor_entry(),    vlp32c_sensor_entry(),
      ouster_sensor_entry(),  // never auto-detected: chosen by its metadata (reader.cpp)
  };
  return entries;
}

std::unique_ptr<FrameBuilder> Decoder::make_frame_builder(const AssemblerConfig&) const {
  return nullptr;
}

const SensorEntry& find_sensor(const std::string& name) {
  std::string known;
  for (const auto& e : sensor_registry()) {
    if (name == e.name) return e;
    known += known.empty() ? "" : ", ";
    known += e.name;
  }
  throw Error("unknown sensor '" + name + "'; known: auto, " + known);
}

}  // namespace lidarnn
