// lidarnn._core.simulate_rs16: the simulator writing a pcap (and ground truth), or returning the
// per-point truth as numpy arrays for tests.
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "lidarnn/error.hpp"
#include "lidarnn/sim/rs16_sim.hpp"
#include "lidarnn/source/source.hpp"
#include "numpy_util.hpp"

namespace nb = nanobind;
using namespace lidarnn;
using lidarnn_py::to_numpy;

namespace {

sim::Rs16SimOptions sim_options(const nb::dict& d) {
  sim::Rs16SimOptions o;
  for (auto [k, v] : d) {
    const std::string key = nb::cast<std::string>(k);
    if (v.is_none()) continue;
    if (key == "rpm") o.rpm = nb::cast<double>(v);
    else if (key == "dual") o.dual = nb::cast<bool>(v);
    else if (key == "frames") o.frames = nb::cast<int>(v);
    else if (key == "distance_resolution_m") o.distance_resolution_m = nb::cast<double>(v);
    else if (key == "vertical_deg") o.vertical_deg = nb::cast<std::vector<double>>(v);
    else if (key == "rx_m") o.rx_m = nb::cast<double>(v);
    else if (key == "noise_m") o.noise_m = nb::cast<double>(v);
    else if (key == "seed") o.seed = nb::cast<uint32_t>(v);
    else if (key == "start_ns") o.start_ns = nb::cast<int64_t>(v);
    else if (key == "difop_period_s") o.difop_period_s = nb::cast<double>(v);
    else if (key == "difop_first") o.difop_first = nb::cast<bool>(v);
    else if (key == "speed_mps") o.speed_mps = nb::cast<double>(v);
    else if (key == "yaw_rate_dps") o.yaw_rate_dps = nb::cast<double>(v);
    else if (key == "scene") o.scene = nb::cast<std::string>(v);
    else if (key == "max_range_m") o.max_range_m = nb::cast<double>(v);
    else if (key == "min_range_m") o.min_range_m = nb::cast<double>(v);
    else if (key == "start_azimuth_deg") o.start_azimuth_deg = nb::cast<double>(v);
    else if (key == "wobble_deg") o.wobble_deg = nb::cast<double>(v);
    else if (key == "pose_every_packet") o.pose_every_packet = nb::cast<bool>(v);
    else throw Error("unknown simulator option '" + key + "'");
  }
  return o;
}

nb::dict truth_dict(const sim::SimOutput& out) {
  const size_t n = out.points.size();
  std::vector<int64_t> stamp(n), packet(n);
  std::vector<uint16_t> az(n), raw(n);
  std::vector<uint8_t> ch(n), ret(n), inten(n);
  std::vector<double> range(n), xyz(3 * n);
  for (size_t i = 0; i < n; ++i) {
    const sim::SimPoint& p = out.points[i];
    stamp[i] = p.stamp_ns;
    packet[i] = p.packet;
    az[i] = p.azimuth_cdeg;
    raw[i] = p.raw;
    ch[i] = p.channel;
    ret[i] = p.ret;
    inten[i] = p.intensity;
    range[i] = p.range_m;
    for (int k = 0; k < 3; ++k) xyz[3 * i + k] = p.xyz_m[k];
  }
  nb::dict d;
  d["stamp_ns"] = to_numpy(std::move(stamp), {n});
  d["packet"] = to_numpy(std::move(packet), {n});
  d["azimuth_cdeg"] = to_numpy(std::move(az), {n});
  d["raw"] = to_numpy(std::move(raw), {n});
  d["channel"] = to_numpy(std::move(ch), {n});
  d["ret"] = to_numpy(std::move(ret), {n});
  d["intensity"] = to_numpy(std::move(inten), {n});
  d["range_m"] = to_numpy(std::move(range), {n});
  d["xyz"] = to_numpy(std::move(xyz), {n, 3});
  std::vector<int64_t> pose_t;
  std::vector<double> pose_m;
  for (const auto& [t, T] : out.poses) {
    pose_t.push_back(t);
    const Eigen::Matrix4d M = T.matrix();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) pose_m.push_back(M(r, c));
  }
  const size_t np = pose_t.size();
  d["pose_stamp_ns"] = to_numpy(std::move(pose_t), {np});
  d["T_world_sensor"] = to_numpy(std::move(pose_m), {np, 4, 4});
  return d;
}

}  // namespace

void bind_sim(nb::module_& m) {
  m.def("simulate_rs16", [](const nb::dict& options, const std::string& pcap_path,
                            const std::string& tum_path, bool truth) -> nb::object {
    const sim::Rs16SimOptions o = sim_options(options);
    sim::SimOutput out;
    {
      nb::gil_scoped_release nogil;
      out = sim::simulate_rs16(o);
      if (!pcap_path.empty()) {
        PcapWriter w(pcap_path);
        for (const auto& r : out.records) w.write(r);
        w.close();
      }
      if (!tum_path.empty()) sim::write_tum(tum_path, out.poses);
    }
    nb::dict d = truth ? truth_dict(out) : nb::dict();
    d["packets"] = out.records.size();
    return d;
  }, nb::arg("options"), nb::arg("pcap_path") = "", nb::arg("tum_path") = "",
     nb::arg("truth") = false);
}
