// lidarnn._core.NN: one engine over a set of base frames; _core.engines(): their names. The
// Python class lidarnn.NearestNeighbors wraps them.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <chrono>
#include <memory>
#include <mutex>
#include <unordered_set>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/engine.hpp"
#include "lidarnn/nn/registry.hpp"
#include "numpy_util.hpp"
#include "options.hpp"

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

/// Marks a query state as used by one query; a second concurrent query with it is a clear error.
class CarryLease {
 public:
  explicit CarryLease(const QueryState* c) : c_(c) {
    if (!c_) return;
    std::lock_guard<std::mutex> lock(mu());
    if (!in_use().insert(c_).second)
      throw Error(
          "this hint's carry is in use by a query in another thread: a carry follows "
          "one series of queries (ICP iterations), so give each thread its own");
  }
  ~CarryLease() {
    if (!c_) return;
    std::lock_guard<std::mutex> lock(mu());
    in_use().erase(c_);
  }
  CarryLease(const CarryLease&) = delete;
  CarryLease& operator=(const CarryLease&) = delete;

 private:
  static std::mutex& mu() {
    static std::mutex m;
    return m;
  }
  static std::unordered_set<const QueryState*>& in_use() {
    static std::unordered_set<const QueryState*> s;
    return s;
  }
  const QueryState* c_;
};

class NN {
 public:
  NN(const std::string& name, const std::vector<nb::tuple>& bases, const BuildOptions& build) {
    std::vector<BaseFrameView> views;
    for (const nb::tuple& t : bases) {
      Grid xyz = nb::cast<Grid>(t[0]);
      Mask valid = nb::cast<Mask>(t[1]);
      Pose pose = nb::cast<Pose>(t[2]);
      if (xyz.shape(2) != 3 || valid.shape(0) != xyz.shape(0) || valid.shape(1) != xyz.shape(1))
        throw Error(
            "base frame arrays disagree: xyz must be (rings, columns, 3), valid (rings, columns)");
      BaseFrameView v;
      v.rings = static_cast<int>(xyz.shape(0));
      v.columns = static_cast<int>(xyz.shape(1));
      v.xyz_m = xyz.data();
      v.valid = valid.data();
      v.T_world_base = to_isometry(pose);
      views.push_back(v);
    }
    engine_ = std::make_unique<Engine>(name, views, build);
  }

  // Options come by value: copied from the Python object while the GIL is held, so another
  // thread changing that object cannot reach a query in flight. The engine is read-only while
  // it answers, so any number of threads may query one NN at once.
  nb::dict query(Points pts, QueryOptions opt) const {
    if (pts.shape(1) != 3) throw Error("points must be (N, 3) float64");
    const double* q = pts.data();
    QueryResult r;
    const double ms = timed([&] {
      run_chunked(pts.shape(0), chunk_queries(), r, [&](size_t i0, size_t m, QueryResult& part) {
        engine_->query(q + 3 * i0, m, opt, part);
      });
    });
    return pack(std::move(r), ms);
  }

  /// query() starting each walk at an earlier neighbour (base, index per query; -1: none), and
  /// with the query state (the carry) of an earlier query (None: none kept). A carry is written
  /// by the query that uses it, so one carry serves one query at a time (a clear error otherwise).
  nb::dict query_hinted(Points pts, QueryOptions opt, Ids hint_base, Ids hint_index,
                        QueryState* carry) const {
    if (pts.shape(1) != 3) throw Error("points must be (N, 3) float64");
    if (hint_base.shape(0) != pts.shape(0) || hint_index.shape(0) != pts.shape(0))
      throw Error("hints: one base and one index per query point");
    check_query_options(opt);  // before the carry is leased
    opt.hint_base = hint_base.data();
    opt.hint_index = hint_index.data();
    opt.state = carry;
    CarryLease lease(carry);
    const double* q = pts.data();
    // a carry holds what one run of queries found for the next run of the same points: one chunk
    const size_t chunk = carry ? pts.shape(0) : chunk_queries();
    QueryResult r;
    const double ms = timed([&] {
      run_chunked(pts.shape(0), chunk, r, [&](size_t i0, size_t m, QueryResult& part) {
        QueryOptions o = opt;
        o.hint_base += i0;
        o.hint_index += i0;
        engine_->query(q + 3 * i0, m, o, part);
      });
    });
    return pack(std::move(r), ms);
  }

  /// A whole frame and its pose: the paper engine starts each cell at its own storage position;
  /// the others get the same world points (invalid cells: no result, no computations).
  nb::dict query_frame(Grid xyz, Mask valid, Pose pose, QueryOptions opt) const {
    if (xyz.shape(2) != 3 || valid.shape(0) != xyz.shape(0) || valid.shape(1) != xyz.shape(1))
      throw Error("frame arrays disagree: xyz must be (rings, columns, 3), valid (rings, columns)");
    const Eigen::Isometry3d T = to_isometry(pose);
    const int rings = static_cast<int>(xyz.shape(0)), cols = static_cast<int>(xyz.shape(1));
    QueryResult r;
    const double ms =
        timed([&] { engine_->query_frame(xyz.data(), valid.data(), rings, cols, T, opt, r); });
    return pack(std::move(r), ms);
  }

  template <class F>
  static double timed(F&& f) {
    nb::gil_scoped_release nogil;
    const auto t0 = std::chrono::steady_clock::now();
    f();
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }

  /// Queries per chunk: about 1e9 candidate distances for brute force, whose cost grows with the
  /// bases, so that Ctrl-C is seen within a second or so; chunks never change an answer.
  size_t chunk_queries() const {
    constexpr size_t kMaxChunk = size_t{1} << 16;
    if (engine_->name() != "brute") return kMaxChunk;
    const size_t points = std::max<size_t>(1, engine_->bases().points());
    return std::clamp<size_t>(size_t{1000000000} / points, 64, kMaxChunk);
  }

  /// Runs `one(first, count, part)` over [0, n) in chunks, appending each part to out, and
  /// checks for Ctrl-C between chunks (Python's KeyboardInterrupt ends the call).
  template <class One>
  static void run_chunked(size_t n, size_t chunk, QueryResult& out, One&& one) {
    if (n <= chunk) {
      one(0, n, out);
      return;
    }
    QueryResult part;
    for (size_t i0 = 0; i0 < n; i0 += chunk) {
      const size_t m = std::min(chunk, n - i0);
      one(i0, m, part);
      append(out, part);
      nb::gil_scoped_acquire gil;
      if (PyErr_CheckSignals() != 0) throw nb::python_error();
    }
  }

  static void append(QueryResult& out, const QueryResult& part) {
    auto cat = [](auto& a, const auto& b) { a.insert(a.end(), b.begin(), b.end()); };
    out.n += part.n;
    out.k = part.k;
    cat(out.sq_dist_m2, part.sq_dist_m2);
    cat(out.base, part.base);
    cat(out.index, part.index);
    cat(out.found, part.found);
    cat(out.computations, part.computations);
  }

  static nb::dict pack(QueryResult&& r, double ms) {
    const size_t n = r.n, k = static_cast<size_t>(r.k);
    nb::dict d;
    d["sq_dist_m2"] = to_numpy(std::move(r.sq_dist_m2), {n, k});
    d["base"] = to_numpy(std::move(r.base), {n, k});
    d["index"] = to_numpy(std::move(r.index), {n, k});
    d["found"] = to_numpy(std::move(r.found), {n, k});
    d["computations"] = to_numpy(std::move(r.computations), {n});
    d["query_ms"] = ms;
    return d;
  }

  double build_ms() const { return engine_->build_ms(); }
  size_t points() const { return engine_->bases().points(); }
  const std::string& name() const { return engine_->name(); }

 private:
  std::unique_ptr<Engine> engine_;
};

}  // namespace

void bind_nn(nb::module_& m) {
  m.def("engines", &engine_names, "The NN engines' names, the default first (nn/registry.cpp).");
  lidarnn_py::bind_config<BuildOptions>(m, "BuildOptions");
  m.def("check_build_options", &check_build_options, nb::arg("options"));
  nb::class_<QueryOptions>(m, "QueryOptions")
      .def(nb::init<>())
      .def_rw("k", &QueryOptions::k)
      .def_rw("max_distance_m", &QueryOptions::max_distance_m)
      .def_rw("threads", &QueryOptions::threads);
  m.def("check_query_options", &check_query_options, nb::arg("options"));
  nb::class_<QueryState>(m, "QueryState")
      .def(nb::init<>())
      .def_rw("margin_m", &QueryState::margin_m)
      .def_ro("reused", &QueryState::reused)
      .def_ro("walked", &QueryState::walked);
  nb::class_<NN>(m, "NN")
      .def(nb::init<const std::string&, const std::vector<nb::tuple>&, const BuildOptions&>(),
           nb::arg("engine"), nb::arg("bases"), nb::arg("build"))
      .def("query", &NN::query)
      .def("query_hinted", &NN::query_hinted, nb::arg("pts"), nb::arg("opt"), nb::arg("hint_base"),
           nb::arg("hint_index"), nb::arg("carry").none())
      .def("query_frame", &NN::query_frame)
      .def_prop_ro("build_ms", &NN::build_ms)
      .def_prop_ro("points", &NN::points)
      .def_prop_ro("engine", &NN::name);
}

// The ceiling brute force is measured against (nn::brute_force_peak_pairs_per_s).
void bind_nn_peak(nb::module_& m) {
  m.def(
      "brute_peak_pairs_per_s",
      [](int reps) {
        std::vector<double> rates;
        nb::gil_scoped_release nogil;
        for (int r = 0; r < reps; ++r) rates.push_back(brute_force_peak_pairs_per_s());
        return rates;
      },
      nb::arg("reps") = 7);
}
