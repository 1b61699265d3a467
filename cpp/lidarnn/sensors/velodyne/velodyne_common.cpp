#include "lidarnn/sensors/velodyne/velodyne_common.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <vector>

#include "lidarnn/error.hpp"

namespace lidarnn::velodyne {

bool is_data_packet(const uint8_t* data, size_t size) {
  if (size != kPacketBytes) return false;
  for (int b = 0; b < kBlocks; ++b)
    if (!block_flag_ok(data + kBlockBytes * b)) return false;
  return true;
}

namespace {
// Two ranges of one laser a firing apart: within 3 % or 20 mm (10 raw at 2 mm).
bool alike(int a, int b) { return std::abs(a - b) <= std::max(10, 3 * std::max(a, b) / 100); }
}  // namespace

int firing_layout(const uint8_t* d) {
  auto dist = [d](int b, int s) { return le16(d + kBlockBytes * b + 4 + 3 * s); };
  int within = 0, within_n = 0, across = 0, across_n = 0;
  for (int b = 0; b < kBlocks; ++b) {
    for (int s = 0; s < kSlots; ++s) {
      const int a = dist(b, s);
      if (a == 0) continue;
      if (s < 16 && dist(b, s + 16) != 0) {
        ++within_n;
        within += alike(a, dist(b, s + 16));
      }
      if (b + 1 < kBlocks && dist(b + 1, s) != 0) {
        ++across_n;
        across += alike(a, dist(b + 1, s));
      }
    }
  }
  if (within_n < 16 || across_n < 16 || across == 0) return 0;
  // ratio of the two "alike" fractions, per packet in shared/data: VLP-16 >= 0.94, HDL-32E <= 0.80;
  // the band between stays undecided (a later packet decides)
  const double ratio = (double(within) / within_n) / (double(across) / across_n);
  if (ratio >= 0.87) return 1;
  if (ratio <= 0.6) return -1;
  return 0;
}

std::optional<int64_t> hour_stamp_ns(uint32_t us_past_hour, int64_t capture_ns) {
  constexpr int64_t kHourNs = 3600LL * 1000000000LL;
  if (us_past_hour >= 3600u * 1000000u) return std::nullopt;
  if (capture_ns == 0) return int64_t{us_past_hour} * 1000;
  const int64_t hour = (capture_ns >= 0 ? capture_ns : capture_ns - kHourNs + 1) / kHourNs;
  int64_t t = hour * kHourNs + int64_t{us_past_hour} * 1000;
  if (t - capture_ns > kHourNs / 2)
    t -= kHourNs;
  else if (capture_ns - t > kHourNs / 2)
    t += kHourNs;
  return t;
}

namespace {

// Lasers the file calibrates: its num_lasers, else every entry with a nonzero correction
// (ROS's 32db.yaml pads 32 lasers with 32 all-zero entries and says num_lasers: 32).
int lasers_in_file(const YAML::Node& root, const std::string& path) {
  if (root["num_lasers"]) {
    const int n = root["num_lasers"].as<int>();
    if (n <= 0) throw Error(path + ": num_lasers " + std::to_string(n) + " is not a laser count");
    return n;
  }
  const YAML::Node lasers = root["lasers"];
  int n = 0;
  for (size_t i = 0; i < lasers.size(); ++i) {
    const YAML::Node l = lasers[i];
    const int id = l["laser_id"] ? l["laser_id"].as<int>() : static_cast<int>(i);
    bool used = false;
    for (const char* k : {"vert_correction", "rot_correction"})
      used |= l[k] && l[k].as<double>() != 0.0;
    if (used) n = std::max(n, id + 1);
  }
  return n;
}

}  // namespace

YamlCalibration read_velodyne_yaml(const std::string& path, int channels,
                                   const std::string& model) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw Error("cannot open calibration file '" + path + "'");
  } catch (const YAML::Exception& e) {
    throw Error(path + ": not a YAML file: " + e.what());
  }
  // a document that is not a map (a scalar, a list) has no 'lasers'; yaml-cpp would throw
  // BadSubscript on the look-up (found by fuzz_calibration)
  if (!root.IsMap() || !root["lasers"] || !root["lasers"].IsSequence())
    throw Error(path + ": no 'lasers' list (Velodyne YAML)");
  const YAML::Node lasers = root["lasers"];
  int in_file = 0;
  try {
    in_file = lasers_in_file(root, path);
  } catch (const YAML::Exception& e) {
    throw Error(path + ": bad Velodyne calibration entry: " + e.what());
  }
  // a VLP-32C file on a VLP-16 would lend it its first 16 lasers (-25 .. deg) unnoticed
  if (in_file > channels || (root["num_lasers"] && in_file != channels))
    throw Error(path + ": a calibration for " + std::to_string(in_file) + " lasers, the " + model +
                " has " + std::to_string(channels) + " (a file for another model?)");
  YamlCalibration out;
  Calibration& cal = out.cal;
  cal.vertical_deg.assign(channels, 0.0);
  cal.horizontal_deg.assign(channels, 0.0);
  std::vector<bool> seen(channels, false);
  const double deg = 180.0 / M_PI;
  try {
    for (size_t i = 0; i < lasers.size(); ++i) {
      const YAML::Node l = lasers[i];
      const int id = l["laser_id"] ? l["laser_id"].as<int>() : static_cast<int>(i);
      if (id < 0) throw Error(path + ": laser " + std::to_string(i) + ": negative laser_id");
      if (id >= channels) continue;  // padding beyond num_lasers (ROS 32db.yaml lists 64)
      if (seen[id]) throw Error(path + ": laser_id " + std::to_string(id) + " twice");
      seen[id] = true;
      const double v = l["vert_correction"].as<double>() * deg;
      const double rot = l["rot_correction"] ? l["rot_correction"].as<double>() * deg : 0.0;
      if (!std::isfinite(v) || std::abs(v) > 90 || !std::isfinite(rot) || std::abs(rot) > 180)
        throw Error(path + ": laser_id " + std::to_string(id) + ": angle out of range");
      cal.vertical_deg[id] = v;
      // the ROS driver turns by -rot_correction: cos(az - rot) (rawdata.cc); ours adds h
      cal.horizontal_deg[id] = -rot;
      bool offsets = false;
      for (const char* k : {"dist_correction", "dist_correction_x", "dist_correction_y",
                            "vert_offset_correction", "horiz_offset_correction"})
        offsets |= l[k] && l[k].as<double>() != 0.0;
      out.offsets_ignored += offsets;
    }
    if (root["distance_resolution"])
      cal.distance_resolution_m = root["distance_resolution"].as<double>();
    else
      cal.distance_resolution_m = 0;
  } catch (const YAML::Exception& e) {
    throw Error(path + ": bad Velodyne calibration entry: " + e.what());
  }
  for (int c = 0; c < channels; ++c)
    if (!seen[c])
      throw Error(path + ": no entry for laser_id " + std::to_string(c) + " (the " + model +
                  " has " + std::to_string(channels) + " lasers, the file " +
                  std::to_string(in_file) + ")");
  if (!(cal.distance_resolution_m >= 0 && cal.distance_resolution_m < 1))
    throw Error(path + ": distance_resolution out of range");
  cal.source = "file:" + path;
  return out;
}

}  // namespace lidarnn::velodyne
