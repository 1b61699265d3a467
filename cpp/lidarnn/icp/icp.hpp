// Scan matching (the paper's "subsequent algorithms" that turn NN pairs into the next R, t):
// point-to-point or point-to-plane ICP, Gauss-Newton on SE(3) (left increments, Eigen), with a
// robust kernel and a max correspondence distance (the search's cut-off), over any NN engine
// (nn::Engine picks one by name).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "lidarnn/nn/engine.hpp"

namespace lidarnn::icp {

enum class Metric { kPointToPoint, kPointToPlane };
enum class Kernel { kNone, kHuber, kCauchy, kGemanMcClure };

struct IcpOptions {
  Metric metric = Metric::kPointToPlane;
  Kernel kernel = Kernel::kGemanMcClure;
  double kernel_scale_m = 0.2;        ///< sigma of the robust kernel
  double max_correspondence_m = 1.0;  ///< pairs farther apart are not used (NN cut-off)
  int max_iterations = 30;
  /// Not an option of a run's config: a request of a caller that shows each query's answer
  /// (the viewer), for IcpResult::query_base / query_computations.
  bool keep_query_details = false;
  /// Converged when an increment is smaller than both, or when two increments in a row cancel
  /// to within both (a two-step cycle: a neighbour flipping between two base points).
  double converged_rotation_rad = 1e-4;
  double converged_translation_m = 1e-4;
  int min_correspondences = 20;  ///< fewer: the result is flagged, the pose not moved
  /// An increment beyond these (rotation, translation) is treated as divergence.
  double max_step_rotation_rad = 0.5, max_step_translation_m = 5.0;
  /// NN search threads (not a user-facing option here: the odometry sets it from its own)
  int threads = 1;
};

Metric parse_metric(const std::string& s);  ///< "point_to_point" | "point_to_plane"
Kernel parse_kernel(const std::string& s);  ///< "none" | "huber" | "cauchy" | "geman_mcclure"
std::string metric_name(Metric m);          ///< the name parse_metric reads
std::string kernel_name(Kernel k);          ///< the name parse_kernel reads

/// The user-facing options of IcpOptions, each once: v(flat name, field, doc). The bindings
/// build the Python classes, the options table and the dict parser from this list.
template <class V>
void visit_options(IcpOptions& o, V&& v) {
  v("metric", o.metric, "ICP metric: point_to_plane | point_to_point");
  v("kernel", o.kernel, "robust kernel: none | huber | cauchy | geman_mcclure");
  v("kernel_scale_m", o.kernel_scale_m, "sigma of the robust kernel, m");
  v("max_correspondence_m", o.max_correspondence_m,
    "final ICP cut-off, m: pairs farther apart are not used");
  v("max_iterations", o.max_iterations, "ICP iterations per stage at most");
  v("converged_rotation_rad", o.converged_rotation_rad,
    "converged when an increment rotates less than this, rad (and moves less than the next)");
  v("converged_translation_m", o.converged_translation_m,
    "converged when an increment moves less than this, m");
  v("min_correspondences", o.min_correspondences,
    "fewer pairs: the frame is flagged, its pose not moved");
}

/// Unit normals of every base cell in the world frame (3 per cell, NaN where unknown), per base
/// in the engine's base order; needed for point-to-plane.
using WorldNormals = std::vector<std::vector<double>>;

struct IcpResult {
  Eigen::Isometry3d T_world_sensor = Eigen::Isometry3d::Identity();
  int iterations = 0;
  bool converged = false;
  /// "" when the result is usable; else why not ("too few correspondences", "diverged", ...).
  std::string failure;
  size_t queries = 0, correspondences = 0;  ///< of the last iteration
  double rmse_m = 0;                        ///< of the last iteration's correspondences
  int64_t computations = 0;                 ///< distance computations over all iterations
  double transform_ms = 0, search_ms = 0, solve_ms = 0;
  std::vector<double> nn_dist_m;  ///< last iteration's correspondence distances
  /// With IcpOptions::keep_query_details, per query of the last iteration: the index into the
  /// targets of the base whose point answered it (-1: none), its distance computations...
  std::vector<int32_t> query_base;
  std::vector<int64_t> query_computations;
  std::vector<float> query_dist_m;  ///< ... and its neighbour's distance (NaN: none)
};

/// What a correspondence points at: base b's cell i is T_world_base * xyz_m[3 i .. 3 i + 2],
/// with world normal normal_world[3 i ..], or else the rotation of T_world_base times
/// normal_sensor[3 i ..] (the same values as rotate_normals; computed for the matched cells
/// only, where a whole frame's rotation costs a new base 0.2-0.6 ms); both null: no normals,
/// point-to-point only.
struct TargetBase {
  const float* xyz_m = nullptr;
  Eigen::Isometry3d T_world_base = Eigen::Isometry3d::Identity();
  const double* normal_world = nullptr;
  const float* normal_sensor = nullptr;
};
/// The NN search ICP runs each iteration: (q_world n x 3, n, options, result), results' base
/// index into the TargetBase list.
using SearchFn =
    std::function<void(const double*, size_t, const nn::QueryOptions&, nn::QueryResult&)>;

/// What one registration leaves for the next of the same points over the same search (the
/// odometry's coarse-to-fine stages): the last neighbours, as hints, and what the engine kept
/// (nn::QueryState). Answers never depend on it.
struct SearchState {
  std::vector<int32_t> hint_base, hint_index;
  nn::QueryState query_state;
  /// Forget hints and the query state (other points follow) but keep the memory for the next.
  void reset() {
    hint_base.clear();
    hint_index.clear();
    query_state.reset();
  }
};

/// Registers sensor-frame points (n x 3, float64) against the targets, starting from T_init.
/// Point-to-plane needs every target's normals (throws lidarnn::Error otherwise). state
/// (optional): taken from and left for another registration of the same points and search.
IcpResult register_points(const SearchFn& search, const std::vector<TargetBase>& targets,
                          const double* p_sensor, size_t n, const Eigen::Isometry3d& T_init,
                          const IcpOptions& opt, SearchState* state = nullptr);
/// The same over one engine's bases; normals: one world-normal array per base (or null).
IcpResult register_points(const nn::Engine& engine, const WorldNormals* normals,
                          const double* p_sensor, size_t n, const Eigen::Isometry3d& T_init,
                          const IcpOptions& opt);

/// World normals of every base of an engine from sensor-frame normals (3 per cell).
std::vector<double> rotate_normals(const Eigen::Isometry3d& T_world_base, const float* n_sensor,
                                   size_t cells);

}  // namespace lidarnn::icp
