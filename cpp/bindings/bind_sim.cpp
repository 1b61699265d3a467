// lidarnn._core.simulate_rs16: the simulator writing a pcap (and ground truth), or returning the
// per-point truth as numpy arrays for tests. lidarnn._core.simulate_spinning: the generic spinning
// LiDAR's per-frame clouds and poses as numpy arrays.
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "lidarnn/error.hpp"
#include "lidarnn/sim/rs16_sim.hpp"
#include "lidarnn/sim/spinning_sim.hpp"
#include "lidarnn/source/source.hpp"
#include "numpy_util.hpp"
#include "options.hpp"

namespace nb = nanobind;
using namespace lidarnn;
using lidarnn_py::option;
using lidarnn_py::option_list;
using lidarnn_py::pose_to_numpy;
using lidarnn_py::to_numpy;

namespace {

sim::Rs16SimOptions sim_options(const nb::dict& d) {
  sim::Rs16SimOptions o;
  for (auto [k, v] : d) {
    const std::string key = nb::cast<std::string>(k);
    if (v.is_none()) continue;
    if (key == "rpm")
      o.rpm = nb::cast<double>(v);
    else if (key == "dual")
      o.dual = nb::cast<bool>(v);
    else if (key == "frames")
      o.frames = nb::cast<int>(v);
    else if (key == "distance_resolution_m")
      o.distance_resolution_m = nb::cast<double>(v);
    else if (key == "vertical_deg")
      o.vertical_deg = nb::cast<std::vector<double>>(v);
    else if (key == "rx_m")
      o.rx_m = nb::cast<double>(v);
    else if (key == "noise_m")
      o.noise_m = nb::cast<double>(v);
    else if (key == "seed")
      o.seed = nb::cast<uint32_t>(v);
    else if (key == "start_ns")
      o.start_ns = nb::cast<int64_t>(v);
    else if (key == "difop_period_s")
      o.difop_period_s = nb::cast<double>(v);
    else if (key == "difop_first")
      o.difop_first = nb::cast<bool>(v);
    else if (key == "speed_mps")
      o.speed_mps = nb::cast<double>(v);
    else if (key == "yaw_rate_dps")
      o.yaw_rate_dps = nb::cast<double>(v);
    else if (key == "scene")
      o.scene = nb::cast<std::string>(v);
    else if (key == "max_range_m")
      o.max_range_m = nb::cast<double>(v);
    else if (key == "min_range_m")
      o.min_range_m = nb::cast<double>(v);
    else if (key == "start_azimuth_deg")
      o.start_azimuth_deg = nb::cast<double>(v);
    else if (key == "wobble_deg")
      o.wobble_deg = nb::cast<double>(v);
    else if (key == "pose_every_packet")
      o.pose_every_packet = nb::cast<bool>(v);
    else
      throw Error("unknown simulator option '" + key + "'");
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

// "beams" is a preset name or the elevation list itself (then the table is "custom").
sim::SpinningSimOptions spinning_options(const nb::dict& d) {
  sim::SpinningSimOptions o;
  bool beams_list = false;
  for (auto [k, v] : d) {
    if (!nb::isinstance<nb::str>(k)) throw Error("option names must be strings");
    const std::string key = nb::cast<std::string>(k);
    if (v.is_none()) continue;
    if (key == "beams") {
      if (PyUnicode_Check(v.ptr())) {
        o.beams = option<std::string>(key, v);
      } else {
        o.beams = "custom";
        o.vertical_deg = option_list<double>(key, v);
        beams_list = true;
      }
    } else if (key == "vertical_deg")
      o.vertical_deg = option_list<double>(key, v);
    else if (key == "firing_offset_ns")
      o.firing_offset_ns = option_list<int64_t>(key, v);
    else if (key == "columns") {
      o.columns = option<int>(key, v);
      if (o.columns < 1)
        throw Error("option 'columns' must be >= 1, got " + std::to_string(o.columns));
    } else if (key == "rpm")
      o.rpm = option<double>(key, v);
    else if (key == "first_frame")
      o.first_frame = option<int>(key, v);
    else if (key == "frames")
      o.frames = option<int>(key, v);
    else if (key == "speed_mps")
      o.speed_mps = option<double>(key, v);
    else if (key == "yaw_rate_dps")
      o.yaw_rate_dps = option<double>(key, v);
    else if (key == "wobble_deg")
      o.wobble_deg = option<double>(key, v);
    else if (key == "scene")
      o.scene = option<std::string>(key, v);
    else if (key == "seed")
      o.seed = option<uint32_t>(key, v);
    else if (key == "noise_m")
      o.noise_m = option<double>(key, v);
    else if (key == "min_range_m")
      o.min_range_m = option<double>(key, v);
    else if (key == "max_range_m")
      o.max_range_m = option<double>(key, v);
    else if (key == "start_ns")
      o.start_ns = option<int64_t>(key, v);
    else if (key == "order")
      o.order = option<std::string>(key, v);
    else if (key == "threads")
      o.threads = option<int>(key, v);
    else
      throw Error("unknown spinning simulator option '" + key + "'");
  }
  if (beams_list && d.contains("vertical_deg") && !d["vertical_deg"].is_none())
    throw Error("give the elevations either as beams=[...] or as vertical_deg, not both");
  return o;
}

nb::dict frame_dict(sim::SpinningFrame&& f, int64_t index) {
  const size_t n = f.stamp_ns.size();
  nb::dict d;
  d["index"] = index;
  d["start_ns"] = f.start_ns;
  d["end_ns"] = f.end_ns;
  d["T_world_sensor_start"] = pose_to_numpy(f.T_world_sensor_start);
  d["T_world_sensor_end"] = pose_to_numpy(f.T_world_sensor_end);
  d["xyz"] = to_numpy(std::move(f.xyz_m), {n, 3});
  d["intensity"] = to_numpy(std::move(f.intensity), {n});
  d["ring"] = to_numpy(std::move(f.ring), {n});
  d["laser"] = to_numpy(std::move(f.laser), {n});
  d["column"] = to_numpy(std::move(f.column), {n});
  d["stamp_ns"] = to_numpy(std::move(f.stamp_ns), {n});
  return d;
}

}  // namespace

void bind_sim(nb::module_& m) {
  m.def(
      "simulate_rs16",
      [](const nb::dict& options, const std::string& pcap_path, const std::string& tum_path,
         bool truth) -> nb::object {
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
      },
      nb::arg("options"), nb::arg("pcap_path") = "", nb::arg("tum_path") = "",
      nb::arg("truth") = false);

  m.def(
      "simulate_spinning",
      [](const nb::dict& options) {
        const sim::SpinningSimOptions o = spinning_options(options);
        sim::SpinningOutput out;
        {
          nb::gil_scoped_release nogil;
          out = sim::simulate_spinning(o);
        }
        sim::SpinningBeams& b = out.beams;
        const size_t lasers = b.vertical_deg.size();
        nb::dict d;
        d["beams"] = b.name;
        d["columns"] = b.columns;
        d["rpm"] = o.rpm;
        d["order"] = o.order;
        d["vertical_deg"] = to_numpy(std::move(b.vertical_deg), {lasers});
        d["firing_offset_ns"] = to_numpy(std::move(b.firing_offset_ns), {lasers});
        d["ring_of_laser"] = to_numpy(std::move(b.ring), {lasers});
        nb::list frames;
        for (size_t k = 0; k < out.frames.size(); ++k)
          frames.append(
              frame_dict(std::move(out.frames[k]), o.first_frame + static_cast<int64_t>(k)));
        d["frames"] = frames;
        return d;
      },
      nb::arg("options"),
      "Simulate a spinning LiDAR (options as lidarnn::sim::SpinningSimOptions; beams a preset "
      "name or an elevation list); per frame xyz (N, 3) float32 in the sensor frame at each "
      "point's stamp_ns, intensity, ring, laser, column, stamp_ns, start/end stamps and poses.");

  m.def(
      "spinning_poses",
      [](const nb::dict& options, nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig> stamps_ns) {
        const sim::SpinningSimOptions o = spinning_options(options);
        const size_t n = stamps_ns.shape(0);
        std::vector<double> m(16 * n);
        {
          nb::gil_scoped_release nogil;
          const sim::Trajectory traj = sim::spinning_trajectory(o);
          for (size_t i = 0; i < n; ++i) {
            const Eigen::Matrix4d T =
                traj.T_world_sensor(static_cast<double>(stamps_ns.data()[i] - o.start_ns) * 1e-9)
                    .matrix();
            for (int r = 0; r < 4; ++r)
              for (int c = 0; c < 4; ++c) m[16 * i + 4 * r + c] = T(r, c);
          }
        }
        return to_numpy(std::move(m), {n, 4, 4});
      },
      nb::arg("options"), nb::arg("stamps_ns"),
      "T_world_sensor (N, 4, 4) of the simulate_spinning drive these options describe, at any "
      "stamps (e.g. every point's stamp_ns).");
}
