#include "lidarnn/nn/engine.hpp"

#include <chrono>
#include <utility>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/paper_search.hpp"

namespace lidarnn::nn {

Engine::Engine(const std::string& name, const std::vector<BaseFrameView>& bases,
               const BuildOptions& build, const Engine* reuse)
    : name_(name), build_(build) {
  const EngineEntry& entry = find_engine(name);
  check_build_options(build);
  const auto t0 = std::chrono::steady_clock::now();
  set_ = std::make_unique<BaseSet>(bases, reuse ? reuse->set_.get() : nullptr, entry.needs_flat);
  parts_ = entry.make(*set_, build,
                      reuse && reuse->name_ == name ? reuse->parts_.object.get() : nullptr);
  build_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;
Engine::~Engine() = default;

void Engine::query(const double* q_world, size_t n, const QueryOptions& opt,
                   QueryResult& out) const {
  check_query_options(opt);
  parts_.query(q_world, n, opt, out);
}

void Engine::query_frame(const float* xyz_sensor_m, const uint8_t* valid, int rings, int columns,
                         const Eigen::Isometry3d& T_world_query, const QueryOptions& opt,
                         QueryResult& out) const {
  check_query_options(opt);
  if (parts_.query_frame) {
    parts_.query_frame(xyz_sensor_m, valid, rings, columns, T_world_query, opt, out);
  } else {
    const std::vector<double> q = PaperSearch::frame_to_world(
        xyz_sensor_m, valid, static_cast<size_t>(rings) * columns, T_world_query);
    parts_.query(q.data(), q.size() / 3, opt, out);
  }
}

void query_merged(const std::vector<const Engine*>& engines, const double* q_world, size_t n,
                  const QueryOptions& opt, QueryResult& out, QueryResult& scratch) {
  if (opt.k != 1) throw Error("merged search: one neighbour per query (k = 1)");
  for (const Engine* e : engines)
    if (e->bases().size() != 1) throw Error("merged search: one base per engine");
  out.reset(n, 1);
  // hints name merged bases, not each engine's own; a query state is one engine's
  QueryOptions one = opt;
  one.hint_base = one.hint_index = nullptr;
  one.state = nullptr;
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
