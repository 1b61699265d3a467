// lidarnn._core.Odometry: the cache -> transform -> search -> ICP -> base loop over
// frames given as numpy grids; lidarnn.Odometry wraps it. Also the ICP of one frame against
// bases (lidarnn.register_frame) and the pose-transform stage.
#include <cmath>
#include <optional>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "lidarnn/error.hpp"
#include "lidarnn/icp/transform.hpp"
#include "lidarnn/odometry/odometry.hpp"
#include "concurrency.hpp"
#include "numpy_util.hpp"
#include "options.hpp"

namespace nb = nanobind;
using namespace lidarnn;

namespace lidarnn_py {

// The ICP metric and kernel are strings in Python, read by icp::parse_metric / parse_kernel.
template <>
struct OptionTraits<icp::Metric> {
  static const char* type_name() { return "str"; }
  static nb::object get(icp::Metric m) { return nb::cast(icp::metric_name(m)); }
  static icp::Metric parse(const std::string& key, nb::handle v) {
    return icp::parse_metric(option<std::string>(key, v));
  }
};

template <>
struct OptionTraits<icp::Kernel> {
  static const char* type_name() { return "str"; }
  static nb::object get(icp::Kernel k) { return nb::cast(icp::kernel_name(k)); }
  static icp::Kernel parse(const std::string& key, nb::handle v) {
    return icp::parse_kernel(option<std::string>(key, v));
  }
};

}  // namespace lidarnn_py

using lidarnn_py::pose_to_numpy;
using lidarnn_py::to_isometry;
using lidarnn_py::to_numpy;

namespace {

using Grid = nb::ndarray<const float, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using Mask = nb::ndarray<const uint8_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Stamps = nb::ndarray<const int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Points = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

/// The config from Odometry's dict: the options of visit_options, and T_world_first.
odometry::OdometryConfig odometry_config(const nb::dict& d) {
  nb::dict options;
  for (auto [k, v] : d)
    if (nb::cast<std::string>(k) != "T_world_first") options[k] = v;
  odometry::OdometryConfig c =
      lidarnn_py::config_from_dict<odometry::OdometryConfig>(options, "odometry ");
  if (d.contains("T_world_first") && !d["T_world_first"].is_none())
    c.T_world_first = to_isometry(nb::cast<lidarnn_py::Pose>(d["T_world_first"]));
  return c;
}

/// The arrays as a frame, read where they are (the call holds them; like numpy's own
/// functions, it reads them without the GIL, so no other thread may write them meanwhile).
FrameView frame_view(const Grid& xyz, const Mask& valid, const Stamps& stamp_ns,
                     int64_t frame_stamp_ns, int64_t end_stamp_ns, int64_t index, bool complete) {
  if (xyz.shape(2) != 3 || valid.shape(0) != xyz.shape(0) || valid.shape(1) != xyz.shape(1) ||
      stamp_ns.shape(0) != xyz.shape(0) || stamp_ns.shape(1) != xyz.shape(1))
    throw Error(
        "frame arrays disagree: xyz (rings, columns, 3), valid and stamp_ns (rings, columns)");
  FrameView f;
  f.rings = static_cast<int>(xyz.shape(0));
  f.columns = static_cast<int>(xyz.shape(1));
  f.index = index;
  f.stamp_ns = frame_stamp_ns;
  f.end_stamp_ns = end_stamp_ns;
  f.complete = complete;
  f.xyz_m = xyz.data();
  f.valid = valid.data();
  f.cell_stamp_ns = stamp_ns.data();
  f.shaped = f.rings > 0 && f.columns > 0;
  return f;
}

nb::dict result_dict(odometry::FrameResult&& r) {
  nb::dict d;
  d["frame_index"] = r.frame_index;
  d["stamp_ns"] = r.stamp_ns;
  d["T_world_sensor"] = pose_to_numpy(r.T_world_sensor);
  d["ok"] = r.ok;
  d["flag"] = r.flag;
  d["base"] = r.base;
  d["iterations"] = r.iterations;
  d["converged"] = r.converged;
  d["queries"] = r.queries;
  d["correspondences"] = r.correspondences;
  d["rmse_m"] = r.rmse_m;
  d["computations"] = r.computations;
  nb::dict ms;
  ms["cache"] = r.cache_ms;
  ms["deskew"] = r.deskew_ms;
  ms["subsample"] = r.subsample_ms;
  ms["transform"] = r.transform_ms;
  ms["search"] = r.search_ms;
  ms["solve"] = r.solve_ms;
  ms["build"] = r.build_ms;
  d["ms"] = ms;
  const size_t n = r.nn_dist_m.size();
  d["nn_dist_m"] = to_numpy(std::move(r.nn_dist_m), {n});
  if (!r.deskewed_xyz_m.empty()) {  // keep_query_details
    const size_t c = r.deskewed_xyz_m.size() / 3;
    d["deskewed_xyz_m"] = to_numpy(std::move(r.deskewed_xyz_m), {c, 3});
  }
  if (!r.base_frames.empty()) {  // keep_query_details
    const size_t q = r.query_base.size(), b = r.base_frames.size();
    d["query_xyz_m"] = to_numpy(std::move(r.query_xyz_m), {q, 3});
    d["query_base"] = to_numpy(std::move(r.query_base), {q});
    d["query_computations"] = to_numpy(std::move(r.query_computations), {q});
    d["query_dist_m"] = to_numpy(std::move(r.query_dist_m), {q});
    d["base_frames"] = to_numpy(std::move(r.base_frames), {b});
  }
  return d;
}

nb::dict cache_dict(const cache::CacheStats& s) {
  nb::dict d;
  d["budget_bytes"] = s.budget_bytes;
  d["slot_bytes"] = s.slot_bytes;
  d["slots"] = s.slots;
  d["allocated_bytes"] = s.allocated_bytes;
  d["occupied"] = s.occupied;
  d["bases"] = s.bases;
  d["written"] = s.written;
  d["cleared"] = s.cleared;
  d["bases_dropped"] = s.bases_dropped;
  d["full"] = s.full;
  return d;
}

/// An Odometry and its guard: the order of registered frames is the trajectory, so two threads
/// registering at once is refused (lidarnn.Error) rather than serialised in an arbitrary order.
/// cache_stats() and engine read state that is safe to read meanwhile (the cache locks).
struct GuardedOdometry {
  explicit GuardedOdometry(const odometry::OdometryConfig& c) : odo(c) {}
  odometry::Odometry odo;
  lidarnn_py::ExclusiveUse use;
};

}  // namespace

nb::list odometry_options_table() { return lidarnn_py::options_table<odometry::OdometryConfig>(); }

void bind_odometry(nb::module_& m) {
  using lidarnn_py::bind_config;
  bind_config<cache::CacheConfig>(m, "CacheConfig");
  bind_config<icp::IcpOptions>(m, "IcpOptions");
  bind_config<odometry::OdometryConfig>(m, "OdometryConfig")
      .def_rw("cache", &odometry::OdometryConfig::cache)
      .def_rw("icp", &odometry::OdometryConfig::icp)
      .def_rw("nn", &odometry::OdometryConfig::nn);

  nb::class_<GuardedOdometry>(m, "Odometry")
      .def(
          "__init__",
          [](GuardedOdometry* self, const nb::dict& config) {
            new (self) GuardedOdometry(odometry_config(config));
          },
          nb::arg("config"))
      .def(
          "register",
          [](GuardedOdometry& g, Grid xyz, Mask valid, Stamps stamp_ns, int64_t frame_stamp_ns,
             int64_t end_stamp_ns, int64_t index, bool complete,
             std::optional<lidarnn_py::Pose> T_guess) {
            lidarnn_py::ExclusiveUse::Lease lease(g.use, "Odometry.register");
            const FrameView f =
                frame_view(xyz, valid, stamp_ns, frame_stamp_ns, end_stamp_ns, index, complete);
            const std::optional<Eigen::Isometry3d> guess =
                T_guess ? std::optional<Eigen::Isometry3d>(to_isometry(*T_guess)) : std::nullopt;
            odometry::FrameResult r;
            {
              nb::gil_scoped_release nogil;
              r = g.odo.register_frame(f, guess ? &*guess : nullptr);
            }
            return result_dict(std::move(r));
          },
          nb::arg("xyz"), nb::arg("valid"), nb::arg("stamp_ns"), nb::arg("frame_stamp_ns"),
          nb::arg("end_stamp_ns"), nb::arg("index"), nb::arg("complete"),
          nb::arg("T_guess") = nb::none())
      .def(
          "keep_query_details",
          [](GuardedOdometry& g, bool on) {
            lidarnn_py::ExclusiveUse::Lease lease(g.use, "Odometry.keep_query_details");
            g.odo.keep_query_details(on);
          },
          nb::arg("on"))
      .def("cache_stats", [](const GuardedOdometry& g) { return cache_dict(g.odo.cache_stats()); })
      .def_prop_ro("engine", [](const GuardedOdometry& g) { return g.odo.config().engine; });

  // the constant-twist interpolation the odometry uses (deskew, poses at stamps)
  m.def(
      "se3_interpolate",
      [](lidarnn_py::Pose delta, double s) {
        if (!std::isfinite(s)) throw Error("se3_interpolate: s must be finite");
        const Eigen::Isometry3d T = icp::se3_interpolate(to_isometry(delta), s);
        std::vector<double> out(16);
        for (int r = 0; r < 4; ++r)
          for (int c = 0; c < 4; ++c) out[4 * r + c] = T.matrix()(r, c);
        return to_numpy(std::move(out), {4, 4});
      },
      nb::arg("delta"), nb::arg("s"));
  m.def(
      "transform_points",
      [](Points p, lidarnn_py::Pose pose) {
        if (p.shape(1) != 3) throw Error("points must be (N, 3) float64");
        std::vector<double> out(3 * p.shape(0));
        icp::transform_points(to_isometry(pose), p.data(), p.shape(0), out.data());
        return to_numpy(std::move(out), {p.shape(0), 3});
      },
      nb::arg("points"), nb::arg("T"));
  m.def(
      "transform_points_fixed",
      [](nb::ndarray<const int32_t, nb::ndim<2>, nb::c_contig> p, lidarnn_py::Pose pose) {
        if (p.shape(1) != 3) throw Error("points must be (N, 3) int32 millimetres");
        const fixed::PoseQ q = icp::quantize_pose(to_isometry(pose));
        std::vector<int32_t> out(3 * p.shape(0));
        icp::transform_points_fixed(q, reinterpret_cast<const fixed::Xyz32*>(p.data()), p.shape(0),
                                    reinterpret_cast<fixed::Xyz32*>(out.data()));
        return to_numpy(std::move(out), {p.shape(0), 3});
      },
      nb::arg("points_mm"), nb::arg("T"));
}
