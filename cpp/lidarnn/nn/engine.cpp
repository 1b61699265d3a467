#include "lidarnn/nn/engine.hpp"

#include <chrono>
#include <utility>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/exact_search.hpp"
#include "lidarnn/nn/kdtree.hpp"
#include "lidarnn/nn/paper_search.hpp"

namespace lidarnn::nn {

const std::vector<std::string>& Engine::methods() {
  static const std::vector<std::string> m = {"exact", "paper", "kdtree", "brute"};
  return m;
}

template <class E, class... Args>
void Engine::make(Args&&... args) {
  auto e = std::make_shared<E>(*set_, std::forward<Args>(args)...);
  engine_ = e;
  query_ = [e](const double* q, size_t n, const QueryOptions& o, QueryResult& r) {
    e->query(q, n, o, r);
  };
}

Engine::Engine(const std::string& method, const std::vector<BaseFrameView>& bases)
    : Engine(method, bases, nullptr) {}

Engine::Engine(const std::string& method, const std::vector<BaseFrameView>& bases,
               const Engine* reuse)
    : method_(method) {
  const auto t0 = std::chrono::steady_clock::now();
  // the flat arrays are read by brute force and the k-d tree only
  set_ = std::make_unique<BaseSet>(bases, reuse ? reuse->set_.get() : nullptr,
                                   method == "brute" || method == "kdtree");
  if (method == "brute")
    make<BruteForce>();
  else if (method == "exact")
    make<ExactSearch>(reuse && reuse->method_ == "exact"
                          ? static_cast<const ExactSearch*>(reuse->engine_.get())
                          : nullptr);
  else if (method == "kdtree")
    make<KdTree>();
  else if (method == "paper") {
    make<PaperSearch>();
    paper_ = std::static_pointer_cast<PaperSearch>(engine_);
  } else {
    throw Error("unknown method '" + method + "'; known: exact, paper, kdtree, brute");
  }
  build_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;
Engine::~Engine() = default;

void Engine::query(const double* q_world, size_t n, const QueryOptions& opt,
                   QueryResult& out) const {
  check_query_options(opt);
  query_(q_world, n, opt, out);
}

void Engine::query_frame(const float* xyz_sensor_m, const uint8_t* valid, int rings, int columns,
                         const Eigen::Isometry3d& T_world_query, const QueryOptions& opt,
                         QueryResult& out) const {
  check_query_options(opt);
  if (paper_) {
    paper_->query_frame(xyz_sensor_m, valid, rings, columns, T_world_query, opt, out);
  } else {
    const std::vector<double> q = PaperSearch::frame_to_world(
        xyz_sensor_m, valid, static_cast<size_t>(rings) * columns, T_world_query);
    query_(q.data(), q.size() / 3, opt, out);
  }
}

void query_merged(const std::vector<const Engine*>& engines, const double* q_world, size_t n,
                  const QueryOptions& opt, QueryResult& out, QueryResult& scratch) {
  if (opt.k != 1) throw Error("merged search: one neighbour per query (k = 1)");
  for (const Engine* e : engines)
    if (e->bases().size() != 1) throw Error("merged search: one base per engine");
  out.reset(n, 1);
  QueryOptions one =
      opt;  // hints name merged bases, not each engine's own; a carry is one engine's
  one.hint_base = one.hint_index = nullptr;
  one.carry = nullptr;
  for (size_t b = 0; b < engines.size(); ++b) {
    engines[b]->query(q_world, n, one, scratch);
    for (size_t i = 0; i < n; ++i) {
      out.computations[i] += scratch.computations[i];
      // strictly better only: an equal distance stays with the earlier (lower) base
      if (scratch.found[i] && (!out.found[i] || scratch.sq_dist_m2[i] < out.sq_dist_m2[i])) {
        out.found[i] = 1;
        out.sq_dist_m2[i] = scratch.sq_dist_m2[i];
        out.base[i] = static_cast<int32_t>(b);
        out.index[i] = scratch.index[i];
      }
    }
  }
}

}  // namespace lidarnn::nn
