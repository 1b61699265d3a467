#include "lidarnn/sensors/ouster/metadata.hpp"

#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "lidarnn/error.hpp"

namespace lidarnn::ouster {

namespace {

using nlohmann::json;

struct NamedProfile {
  Profile profile;
  const char* name;
  Layout layout;
};

Layout eudp(int pixel_bytes) {
  Layout l;
  l.packet_header = 32;
  l.column_header = 12;
  l.packet_footer = 32;
  l.pixel_bytes = pixel_bytes;
  return l;
}

// The byte offsets are those of the sensor's firmware user manual (packet formats) and of
// ouster-sdk's profile tables, which the oracle test checks on the shared captures.
std::vector<NamedProfile> make_profiles() {
  Layout legacy;
  legacy.column_header = 16;
  legacy.column_footer = 4;
  legacy.pixel_bytes = 12;
  legacy.legacy = true;
  legacy.range_mask = 0xFFFFF;
  legacy.signal_at[0] = 6;
  legacy.near_ir_at = 8;

  Layout single = eudp(12);
  single.range_mask = 0x7FFFF;
  single.signal_at[0] = 6;
  single.near_ir_at = 8;

  Layout dual = eudp(16);
  dual.returns = 2;
  dual.range_mask = 0x7FFFF;
  dual.range_at[1] = 4;
  dual.reflectivity_at[0] = 3;
  dual.reflectivity_at[1] = 7;
  dual.signal_at[0] = 8;
  dual.signal_at[1] = 10;
  dual.near_ir_at = 12;

  Layout low = eudp(4);  // low data rate: 8 mm range units, near-IR in 16ths
  low.range_bytes = 2;
  low.range_mask = 0x7FFF;
  low.range_scale = 8;
  low.reflectivity_at[0] = 2;
  low.near_ir_at = 3;
  low.near_ir_bytes = 1;
  low.near_ir_scale = 16;

  Layout fusa = low;
  fusa.pixel_bytes = 8;
  fusa.fusa = true;
  fusa.returns = 2;
  fusa.range_at[1] = 4;
  fusa.reflectivity_at[1] = 6;

  return {{Profile::kLegacy, "LEGACY", legacy},
          {Profile::kRng19Rfl8Sig16Nir16, "RNG19_RFL8_SIG16_NIR16", single},
          {Profile::kRng19Rfl8Sig16Nir16Dual, "RNG19_RFL8_SIG16_NIR16_DUAL", dual},
          {Profile::kRng15Rfl8Nir8, "RNG15_RFL8_NIR8", low},
          {Profile::kFusaRng15Rfl8Nir8Dual, "FUSA_RNG15_RFL8_NIR8_DUAL", fusa}};
}

const std::vector<NamedProfile>& profiles() {
  static const std::vector<NamedProfile> all = make_profiles();
  return all;
}

// --- typed access to the JSON, every failure naming the file and the field ---

[[noreturn]] void bad(const std::string& file, const std::string& field, const std::string& why) {
  throw Error(file + ": Ouster metadata field '" + field + "' " + why);
}

const json* find(const json& obj, std::initializer_list<const char*> path) {
  const json* j = &obj;
  for (const char* k : path) {
    if (!j->is_object()) return nullptr;
    auto it = j->find(k);
    if (it == j->end()) return nullptr;
    j = &*it;
  }
  return j;
}

struct Doc {
  const json& root;
  const std::string& file;
  bool current;  ///< the current layout (nested objects), else the flat one

  /// The field at its place in this layout: `nested` in the current one, `flat` in the other.
  const json* at(std::initializer_list<const char*> nested,
                 std::initializer_list<const char*> flat) const {
    return find(root, current ? nested : flat);
  }
  static std::string name(std::initializer_list<const char*> path) {
    std::string s;
    for (const char* k : path) s += (s.empty() ? "" : ".") + std::string(k);
    return s;
  }
  const json& need(std::initializer_list<const char*> nested,
                   std::initializer_list<const char*> flat) const {
    const json* j = at(nested, flat);
    if (!j || j->is_null()) bad(file, name(current ? nested : flat), "is missing");
    return *j;
  }
  std::string field(std::initializer_list<const char*> nested,
                    std::initializer_list<const char*> flat) const {
    return name(current ? nested : flat);
  }
};

double number(const Doc& d, const json& j, const std::string& field) {
  if (!j.is_number() || !std::isfinite(j.get<double>())) bad(d.file, field, "must be a number");
  return j.get<double>();
}

int integer(const Doc& d, const json& j, const std::string& field, int lo, int hi) {
  const double v = number(d, j, field);
  if (v != std::floor(v) || v < lo || v > hi)
    bad(d.file, field,
        "must be an integer in " + std::to_string(lo) + ".." + std::to_string(hi) + ", got " +
            j.dump());
  return static_cast<int>(v);
}

std::vector<double> numbers(const Doc& d, const json& j, const std::string& field,
                            size_t want = 0) {
  if (!j.is_array()) bad(d.file, field, "must be a list of numbers");
  if (want && j.size() != want)
    bad(d.file, field,
        "has " + std::to_string(j.size()) + " entries, expected " + std::to_string(want));
  std::vector<double> out;
  for (const json& v : j) out.push_back(number(d, v, field));
  return out;
}

std::string text(const Doc& d, const json* j, const std::string& field, std::string dflt = "") {
  if (!j || j->is_null()) return dflt;
  if (j->is_string()) return j->get<std::string>();
  if (j->is_number_integer()) return std::to_string(j->get<int64_t>());
  bad(d.file, field, "must be a string");
}

std::array<double, 16> matrix(const Doc& d, const json& j, const std::string& field) {
  const std::vector<double> v = numbers(d, j, field, 16);
  std::array<double, 16> m{};
  for (int i = 0; i < 16; ++i) m[i] = v[i];
  if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1)
    bad(d.file, field, "must be a 4 x 4 homogeneous transform (last row 0 0 0 1)");
  return m;
}

void read_beams(const Doc& d, Metadata& m) {
  const int h = m.pixels_per_column;
  const std::string alt =
      d.field({"beam_intrinsics", "beam_altitude_angles"}, {"beam_altitude_angles"});
  m.beam_altitude_deg = numbers(
      d, d.need({"beam_intrinsics", "beam_altitude_angles"}, {"beam_altitude_angles"}), alt, h);
  m.beam_azimuth_deg =
      numbers(d, d.need({"beam_intrinsics", "beam_azimuth_angles"}, {"beam_azimuth_angles"}),
              d.field({"beam_intrinsics", "beam_azimuth_angles"}, {"beam_azimuth_angles"}), h);
  for (size_t b = 0; b < m.beam_altitude_deg.size(); ++b)
    if (std::abs(m.beam_altitude_deg[b]) > 90 || std::abs(m.beam_azimuth_deg[b]) > 360)
      bad(d.file, alt, "holds an angle out of range at beam " + std::to_string(b));
  const json& origin = d.need({"beam_intrinsics", "lidar_origin_to_beam_origin_mm"},
                              {"lidar_origin_to_beam_origin_mm"});
  m.lidar_origin_to_beam_origin_mm =
      number(d, origin,
             d.field({"beam_intrinsics", "lidar_origin_to_beam_origin_mm"},
                     {"lidar_origin_to_beam_origin_mm"}));
  const json* b2l =
      d.at({"beam_intrinsics", "beam_to_lidar_transform"}, {"beam_to_lidar_transform"});
  if (b2l && !b2l->is_null()) {
    m.beam_to_lidar_transform = matrix(
        d, *b2l,
        d.field({"beam_intrinsics", "beam_to_lidar_transform"}, {"beam_to_lidar_transform"}));
  } else {  // older files: a translation along x by the beam origin offset (as ouster-sdk does)
    m.beam_to_lidar_transform = {
        1, 0, 0, m.lidar_origin_to_beam_origin_mm, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  }
  m.lidar_to_sensor_transform = matrix(
      d, d.need({"lidar_intrinsics", "lidar_to_sensor_transform"}, {"lidar_to_sensor_transform"}),
      d.field({"lidar_intrinsics", "lidar_to_sensor_transform"}, {"lidar_to_sensor_transform"}));
}

void read_format(const Doc& d, Metadata& m) {
  auto fmt = [&](const char* k) { return d.at({"lidar_data_format", k}, {"data_format", k}); };
  auto fmt_name = [&](const char* k) {
    return d.field({"lidar_data_format", k}, {"data_format", k});
  };
  auto need = [&](const char* k) -> const json& {
    const json* j = fmt(k);
    if (!j || j->is_null()) bad(d.file, fmt_name(k), "is missing");
    return *j;
  };
  m.pixels_per_column =
      integer(d, need("pixels_per_column"), fmt_name("pixels_per_column"), 1, 128);
  m.columns_per_frame =
      integer(d, need("columns_per_frame"), fmt_name("columns_per_frame"), 1, 4096);
  const json* cpp = fmt("columns_per_packet");
  m.columns_per_packet =
      cpp ? integer(d, *cpp, fmt_name("columns_per_packet"), 1, m.columns_per_frame) : 16;
  const std::string shift = fmt_name("pixel_shift_by_row");
  for (double s : numbers(d, need("pixel_shift_by_row"), shift, m.pixels_per_column)) {
    if (s != std::floor(s) || std::abs(s) > m.columns_per_frame)
      bad(d.file, shift, "must hold integers within +-columns_per_frame");
    m.pixel_shift_by_row.push_back(static_cast<int>(s));
  }
  m.column_window = {0, m.columns_per_frame - 1};
  if (const json* w = fmt("column_window"); w && !w->is_null()) {
    const std::vector<double> v = numbers(d, *w, fmt_name("column_window"), 2);
    for (int i = 0; i < 2; ++i) {
      if (v[i] != std::floor(v[i]) || v[i] < 0 || v[i] >= m.columns_per_frame)
        bad(d.file, fmt_name("column_window"),
            "must hold two measurement ids below columns_per_frame");
      m.column_window[i] = static_cast<int>(v[i]);
    }
  }
  const json* prof = fmt("udp_profile_lidar");
  m.udp_profile_lidar =
      text(d, prof, fmt_name("udp_profile_lidar"), "LEGACY");  // absent: fw 2.0-2.1
  m.profile = profile_from_name(m.udp_profile_lidar, d.file + ": " + fmt_name("udp_profile_lidar"));
}

void read_identity(const Doc& d, Metadata& m) {
  auto port = [&](const char* k, int dflt) {
    const json* j = d.at({"config_params", k}, {k});
    if (!j || j->is_null() || (j->is_string() && j->get<std::string>().empty())) return dflt;
    return integer(d, *j, d.field({"config_params", k}, {k}), 0, 65535);
  };
  m.udp_port_lidar = port("udp_port_lidar", 7502);
  m.udp_port_imu = port("udp_port_imu", 7503);
  if (m.udp_port_lidar == 0) m.udp_port_lidar = 7502;
  if (m.udp_port_imu == 0) m.udp_port_imu = 7503;
  m.prod_line = text(d, d.at({"sensor_info", "prod_line"}, {"prod_line"}), "prod_line");
  m.serial = text(d, d.at({"sensor_info", "prod_sn"}, {"prod_sn"}), "prod_sn");
  m.firmware = text(d, d.at({"sensor_info", "image_rev"}, {"image_rev"}), "image_rev");
  m.lidar_mode = text(d, d.at({"config_params", "lidar_mode"}, {"lidar_mode"}), "lidar_mode");
}

bool has_beam_angles(const json& root) {
  return root.is_object() && (find(root, {"beam_intrinsics", "beam_altitude_angles"}) ||
                              find(root, {"beam_altitude_angles"}));
}

}  // namespace

const Layout& layout_of(Profile p) {
  for (const NamedProfile& n : profiles())
    if (n.profile == p) return n.layout;
  return profiles().front().layout;
}

const char* profile_name(Profile p) {
  for (const NamedProfile& n : profiles())
    if (n.profile == p) return n.name;
  return "?";
}

Profile profile_from_name(const std::string& name, const std::string& where) {
  std::string known;
  for (const NamedProfile& n : profiles()) {
    if (name == n.name) return n.profile;
    known += (known.empty() ? "" : ", ") + std::string(n.name);
  }
  throw Error(where + ": lidar packet profile '" + name + "' is not decoded; decoded: " + known);
}

bool looks_like_metadata(const std::string& text) {
  return has_beam_angles(json::parse(text, nullptr, false));
}

Metadata parse_metadata(const std::string& text, const std::string& name) {
  json root;
  try {
    root = json::parse(text);
  } catch (const json::exception& e) {
    throw Error(name + ": not JSON (" + e.what() + ")");
  }
  if (!has_beam_angles(root))
    throw Error(name +
                ": not Ouster sensor metadata (no beam_intrinsics.beam_altitude_angles nor "
                "beam_altitude_angles)");
  const Doc d{root, name, find(root, {"beam_intrinsics"}) != nullptr};
  Metadata m;
  m.path = name;
  read_format(d, m);
  read_beams(d, m);
  read_identity(d, m);
  return m;
}

Metadata read_metadata(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open Ouster metadata file '" + path + "'");
  std::ostringstream s;
  s << in.rdbuf();
  return parse_metadata(s.str(), path);
}

}  // namespace lidarnn::ouster
