// One NN engine of issue B chosen at run time, over one set of base frames. The engines share a
// call shape, not a base class (traits, as small_gicp): Engine holds one behind a closure, so
// callers (bindings, ICP, odometry) pick "exact", "paper", "kdtree" or "brute" by name.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

class PaperSearch;

class Engine {
 public:
  /// Throws lidarnn::Error on an unknown method or inconsistent frames.
  Engine(const std::string& method, const std::vector<BaseFrameView>& bases);
  /// The same, reusing what `reuse` (an earlier engine of the same method, or nullptr) prepared
  /// for the bases it shares by BaseFrameView::key: world points, and the exact engine's leaves.
  /// Answers are those of a fresh engine.
  Engine(const std::string& method, const std::vector<BaseFrameView>& bases, const Engine* reuse);
  Engine(Engine&&) noexcept;
  Engine& operator=(Engine&&) noexcept;
  ~Engine();

  /// q_world: n x 3 row-major.
  void query(const double* q_world, size_t n, const QueryOptions& opt, QueryResult& out) const;
  /// A whole organized frame with its pose T_world_query: the paper engine starts each cell at
  /// its own storage position; the others get the same world points (invalid cells: no result).
  void query_frame(const float* xyz_sensor_m, const uint8_t* valid, int rings, int columns,
                   const Eigen::Isometry3d& T_world_query, const QueryOptions& opt,
                   QueryResult& out) const;

  const BaseSet& bases() const { return *set_; }
  const std::string& method() const { return method_; }
  double build_ms() const { return build_ms_; }  ///< base set + engine structures

  static const std::vector<std::string>& methods();

 private:
  template <class E, class... Args>
  void make(Args&&... args);

  std::string method_;
  std::unique_ptr<BaseSet> set_;
  std::shared_ptr<void> engine_;
  std::shared_ptr<PaperSearch> paper_;  // the one engine with a frame-native query
  std::function<void(const double*, size_t, const QueryOptions&, QueryResult&)> query_;
  double build_ms_ = 0;
};

/// One nearest neighbour (k = 1) over several engines, each over its own bases: the best answer
/// wins, ties to the earlier engine, so engines over one base each, in base order, answer exactly
/// as one engine over all the bases would (base = the engine's position). scratch: reused.
void query_merged(const std::vector<const Engine*>& engines, const double* q_world, size_t n,
                  const QueryOptions& opt, QueryResult& out, QueryResult& scratch);

}  // namespace lidarnn::nn
