// lidarnn._core.NN: one engine over a set of base frames (issue B). The Python class
// lidarnn.NearestNeighbors wraps it.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <chrono>
#include <memory>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/engine.hpp"
#include "lidarnn/nn/exact_search.hpp"
#include "numpy_util.hpp"

namespace nb = nanobind;
using namespace lidarnn;
using namespace lidarnn::nn;
using lidarnn_py::to_isometry;
using lidarnn_py::to_numpy;

namespace {

using Grid = nb::ndarray<const float, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using Mask = nb::ndarray<const uint8_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using lidarnn_py::Pose;
using Points = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Ids = nb::ndarray<const int32_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

class NN {
 public:
  NN(const std::string& method, const std::vector<nb::tuple>& bases) {
    std::vector<BaseFrameView> views;
    for (const nb::tuple& t : bases) {
      Grid xyz = nb::cast<Grid>(t[0]);
      Mask valid = nb::cast<Mask>(t[1]);
      Pose pose = nb::cast<Pose>(t[2]);
      if (xyz.shape(2) != 3 || valid.shape(0) != xyz.shape(0) || valid.shape(1) != xyz.shape(1))
        throw Error("base frame arrays disagree: xyz must be (rings, columns, 3), valid (rings, columns)");
      BaseFrameView v;
      v.rings = static_cast<int>(xyz.shape(0));
      v.columns = static_cast<int>(xyz.shape(1));
      v.xyz_m = xyz.data();
      v.valid = valid.data();
      v.T_world_base = to_isometry(pose);
      views.push_back(v);
    }
    engine_ = std::make_unique<Engine>(method, views);
  }

  nb::dict query(Points pts, const QueryOptions& opt) const {
    if (pts.shape(1) != 3) throw Error("points must be (N, 3) float64");
    QueryResult r;
    const double ms = timed([&] { engine_->query(pts.data(), pts.shape(0), opt, r); });
    return pack(std::move(r), ms);
  }

  /// query() starting each walk at an earlier neighbour (base, index per query; -1: none), and
  /// with the exact engine's carry from an earlier query (None: none kept).
  nb::dict query_hinted(Points pts, const QueryOptions& opt, Ids hint_base, Ids hint_index,
                        ExactCarry* carry) const {
    if (pts.shape(1) != 3) throw Error("points must be (N, 3) float64");
    if (hint_base.shape(0) != pts.shape(0) || hint_index.shape(0) != pts.shape(0))
      throw Error("hints: one base and one index per query point");
    QueryOptions o = opt;
    o.hint_base = hint_base.data();
    o.hint_index = hint_index.data();
    o.carry = carry;
    QueryResult r;
    const double ms = timed([&] { engine_->query(pts.data(), pts.shape(0), o, r); });
    return pack(std::move(r), ms);
  }

  /// A whole frame and its pose: the paper engine starts each cell at its own storage position;
  /// the others get the same world points (invalid cells: no result, no computations).
  nb::dict query_frame(Grid xyz, Mask valid, Pose pose, const QueryOptions& opt) const {
    if (xyz.shape(2) != 3 || valid.shape(0) != xyz.shape(0) || valid.shape(1) != xyz.shape(1))
      throw Error("frame arrays disagree: xyz must be (rings, columns, 3), valid (rings, columns)");
    const Eigen::Isometry3d T = to_isometry(pose);
    const int rings = static_cast<int>(xyz.shape(0)), cols = static_cast<int>(xyz.shape(1));
    QueryResult r;
    const double ms = timed(
        [&] { engine_->query_frame(xyz.data(), valid.data(), rings, cols, T, opt, r); });
    return pack(std::move(r), ms);
  }

  template <class F>
  static double timed(F&& f) {
    nb::gil_scoped_release nogil;
    const auto t0 = std::chrono::steady_clock::now();
    f();
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }

  static nb::dict pack(QueryResult&& r, double ms) {
    const size_t n = r.n, k = static_cast<size_t>(r.k);
    nb::dict d;
    d["sq_dist"] = to_numpy(std::move(r.sq_dist_m2), {n, k});
    d["base"] = to_numpy(std::move(r.base), {n, k});
    d["index"] = to_numpy(std::move(r.index), {n, k});
    d["found"] = to_numpy(std::move(r.found), {n, k});
    d["computations"] = to_numpy(std::move(r.computations), {n});
    d["query_ms"] = ms;
    return d;
  }

  double build_ms() const { return engine_->build_ms(); }
  size_t points() const { return engine_->bases().points(); }
  const std::string& method() const { return engine_->method(); }

 private:
  std::unique_ptr<Engine> engine_;
};

}  // namespace

void bind_nn(nb::module_& m) {
  nb::class_<QueryOptions>(m, "QueryOptions")
      .def(nb::init<>())
      .def_rw("k", &QueryOptions::k)
      .def_rw("max_distance_m", &QueryOptions::max_distance_m)
      .def_rw("nnt_m", &QueryOptions::nnt_m)
      .def_rw("lookahead", &QueryOptions::lookahead)
      .def_rw("threads", &QueryOptions::threads);
  nb::class_<ExactCarry>(m, "ExactCarry")
      .def(nb::init<>())
      .def_rw("margin_m", &ExactCarry::margin_m)
      .def_ro("reused", &ExactCarry::reused)
      .def_ro("walked", &ExactCarry::walked);
  nb::class_<NN>(m, "NN")
      .def(nb::init<const std::string&, const std::vector<nb::tuple>&>(), nb::arg("method"),
           nb::arg("bases"))
      .def("query", &NN::query)
      .def("query_hinted", &NN::query_hinted, nb::arg("pts"), nb::arg("opt"), nb::arg("hint_base"),
           nb::arg("hint_index"), nb::arg("carry").none())
      .def("query_frame", &NN::query_frame)
      .def_prop_ro("build_ms", &NN::build_ms)
      .def_prop_ro("points", &NN::points)
      .def_prop_ro("method", &NN::method);
}

// The ceiling brute force is measured against (nn::brute_force_peak_pairs_per_s).
void bind_nn_peak(nb::module_& m) {
  m.def("brute_peak_pairs_per_s", [](int reps) {
    std::vector<double> rates;
    nb::gil_scoped_release nogil;
    for (int r = 0; r < reps; ++r) rates.push_back(brute_force_peak_pairs_per_s());
    return rates;
  }, nb::arg("reps") = 7);
}
