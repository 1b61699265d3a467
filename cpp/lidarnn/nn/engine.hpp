// One NN engine chosen at run time by name (nn/registry.cpp lists them), over one set of base
// frames. The engines share a call shape, not a base class (traits, as small_gicp): Engine holds
// one behind a closure, so callers (bindings, ICP, odometry) pick one by name.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/registry.hpp"

namespace lidarnn::nn {

class Engine {
 public:
  /// name: one of engine_names(); build: the engine's build parameters; reuse: an earlier engine
  /// of the same name (or nullptr) whose preparation for the bases it shares by
  /// BaseFrameView::key is reused (world points, and the exact engine's leaves). Answers are
  /// those of a fresh engine. Throws lidarnn::Error on an unknown name, bad build options or
  /// inconsistent frames.
  Engine(const std::string& name, const std::vector<BaseFrameView>& bases,
         const BuildOptions& build = {}, const Engine* reuse = nullptr);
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
  const std::string& name() const { return name_; }
  const BuildOptions& build_options() const { return build_; }
  double build_ms() const { return build_ms_; }  ///< base set + engine structures

 private:
  std::string name_;
  BuildOptions build_;
  std::unique_ptr<BaseSet> set_;
  EngineParts parts_;
  double build_ms_ = 0;
};

/// One nearest neighbour (k = 1) over several engines, each over its own bases: the best answer
/// wins, ties to the earlier engine, so engines over one base each, in base order, answer exactly
/// as one engine over all the bases would (base = the engine's position). scratch: reused.
void query_merged(const std::vector<const Engine*>& engines, const double* q_world, size_t n,
                  const QueryOptions& opt, QueryResult& out, QueryResult& scratch);

}  // namespace lidarnn::nn
