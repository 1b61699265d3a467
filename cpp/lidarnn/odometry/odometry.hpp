// The odometry loop of the paper's system, one frame at a time, as its named parts:
//   motion model (predict, constant velocity) -> preprocessing (deskew, cache write, range gate,
//   voxel subsample) -> engine set (rebuilt when the bases changed) -> ICP stages on the cut-off
//   schedule (transform + search + solve) -> base policy (mark Base, or clear the slot).
// A frame that cannot be registered (no valid cell, too few correspondences, divergence, a full
// cache) is flagged, gets the predicted pose, and the loop goes on with the next frame.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/cache/frame_cache.hpp"
#include "lidarnn/frame/frame.hpp"
#include "lidarnn/icp/icp.hpp"
#include "lidarnn/nn/parallel.hpp"
#include "lidarnn/odometry/base_policy.hpp"
#include "lidarnn/odometry/cutoff_schedule.hpp"
#include "lidarnn/odometry/engine_set.hpp"
#include "lidarnn/odometry/motion_model.hpp"
#include "lidarnn/odometry/preprocess.hpp"

namespace lidarnn::odometry {

/// The most base frames an odometry searches (the paper's n is 5).
inline constexpr int kMaxBases = 64;

/// The odometry's ICP: converged at steps under 0.5 mm and 0.5 mrad (IcpOptions' 0.1 suits a
/// one-off registration). Each frame starts from a prediction, so the last steps only polish:
/// measured on real frames moved along a path and on the simulated drives, the same error
/// (within 1 mm) and 3-7 % less time than at 0.1 mm / 0.1 mrad.
inline icp::IcpOptions odometry_icp_options() {
  icp::IcpOptions o;
  o.converged_rotation_rad = 5e-4;
  o.converged_translation_m = 5e-4;
  return o;
}

struct OdometryConfig {
  std::string engine = "exact";  ///< a name of nn::engine_names() (nn/registry.cpp)
  /// One engine over all bases, rebuilt when they change (fewer computations per query: the
  /// best so far in one base prunes the others), or one engine per base (a new base costs one
  /// base's build; answers merged by nn::query_merged). Same results either way.
  bool combined_engine = true;
  /// Threads of one frame's match: the NN search, deskew and a new base's normals split their
  /// points between this many (results do not depend on it: each point is computed alone, and
  /// what is summed is summed in one order). lidarnn.pipeline (`lidarnn odometry`) also reads
  /// and organizes the next frame on a thread of its own when this is above 1.
  int threads = 2;
  cache::CacheConfig cache;
  icp::IcpOptions icp = odometry_icp_options();
  nn::BuildOptions nn{0.2, 50};  ///< the engine's build parameters (the paper engine's NNT)
  double voxel_m = 1.0;          ///< query subsampling: one point per voxel (0: every point)
  /// Base thinning: the engine searches one point per voxel of this edge in each base frame
  /// (the first in scan order; the cache keeps the whole frame, normals come from all of it).
  /// 0: every valid point, as the paper stores them.
  double base_voxel_m = 0.2;
  /// The bases thinned together: a later base searches no point in a world voxel (of
  /// base_voxel_m) where an earlier one searches a point, so the engine holds a surface seen
  /// from several bases once, not once per base (the older base's point is kept).
  bool thin_bases_together = true;
  double min_range_m = 0.0, max_range_m = 1e9;  ///< query points outside are not used
  /// Undo the motion during the sweep (per-point stamps): each point is moved to the sensor
  /// frame at the middle of its sweep, the time the odometry's own poses refer to; the pose
  /// reported is the one at the frame's stamp, interpolated with the motion just estimated.
  bool deskew = true;
  /// Coarse-to-fine cut-offs: the first ICP stage uses 3 sigma of recent prediction errors
  /// (this much before any is known), halving down to icp.max_correspondence_m.
  double initial_threshold_m = 4.0;
  /// The coarse stages (every one but the last, at icp.max_correspondence_m) match every
  /// coarse_stride-th query point only: they only have to bring the pose within the next
  /// stage's cut-off, and while the motion is still unknown their ICP steps are too long for
  /// the exact engine's carry, so each of their iterations searches every query afresh. The
  /// last stage matches every point; a coarse stage that fails on the subset runs again on
  /// every point. 1 (the default), or a subset of fewer than max(64, 2 x
  /// icp.min_correspondences) points: every stage matches every point. Measured with 4: the
  /// worst frame of the simulated streets (the second, matched before any motion is known)
  /// 11-16 -> 8 ms at the same ATE, but a real Helios frame moved by 2 m and 10 deg converged
  /// 12 deg off (332 mm against 18 mm), hence off by default.
  int coarse_stride = 1;
  /// The first frame matched with a known motion (the third) tries the last stage alone from
  /// its constant-velocity prediction, and keeps it if it converged within a third of
  /// icp.max_correspondence_m of the prediction (CutoffSchedule); false: the stages from
  /// initial_threshold_m, as for the second frame.
  bool first_prediction_trial = true;
  double ref_range_m = 20.0;  ///< a rotation error counts as the shift it causes this far out
  // base decision (after a frame is registered)
  /// Translation from the newest base, or (next) rotation from it, that makes a candidate.
  /// 1.5 m: every base is a rebuild of the engine and a thinning of the frame, the most of a
  /// frame's time after the search on real frames 1.3 m apart (a car at 47 km/h), where 1.5 m
  /// against 1 m halves the rebuilds: 30-50 % less time on four real captures moved along a path
  /// (bench/odometry.py), lower error too (drift builds up at each base). 2 m lost a 30-frame
  /// 20 m/s, 30 deg/s drive past its 20th frame, where the scan overlaps its bases little (6.8 m
  /// ATE, 9 frames flagged; 18 mm with 1 and 1.5 m; a test).
  double base_min_translation_m = 1.5;
  double base_min_rotation_deg = 5.0;
  double base_min_inlier_fraction = 0.2;  ///< and the match must have used this many queries
  Eigen::Isometry3d T_world_first = Eigen::Isometry3d::Identity();  ///< pose of the first frame
  /// Register frames that do not cover a revolution (Frame::complete false: a capture's partial
  /// first and last sweeps). Off: such a frame is skipped (flagged, given the predicted pose)
  /// and never becomes the world or a base: a partial first sweep made the base of a static
  /// VLP-16 capture, which the next frames then matched 0.8 m off and diverged from.
  bool include_incomplete = false;
};

struct FrameResult {
  int64_t frame_index = 0, stamp_ns = 0;
  Eigen::Isometry3d T_world_sensor = Eigen::Isometry3d::Identity();  ///< at stamp_ns
  bool ok = true;  ///< registered (or the first frame); false: flagged, see `flag`
  std::string flag;
  bool base = false;  ///< kept as a base frame
  int iterations = 0;
  bool converged = false;
  size_t queries = 0, correspondences = 0;
  double rmse_m = 0;
  int64_t computations = 0;  ///< distance computations of the search, all iterations
  // stage times (ms) spent on this frame
  double cache_ms = 0, deskew_ms = 0, subsample_ms = 0, transform_ms = 0, search_ms = 0,
         solve_ms = 0, build_ms = 0;
  std::vector<double> nn_dist_m;  ///< final correspondence distances
  /// With Odometry::keep_query_details (the viewer, run outputs), the final match's queries: in
  /// the sensor frame (deskewed, subsampled; 3 per query), the base that answered each (an index
  /// into base_frames, -1: none), its distance computations, and the frame index of each base.
  std::vector<float> query_xyz_m;
  std::vector<int32_t> query_base;
  std::vector<int64_t> query_computations;
  std::vector<float> query_dist_m;  ///< the answer's distance (NaN: none)
  std::vector<int64_t> base_frames;
  std::vector<float> deskewed_xyz_m;  ///< ... and the whole grid as matched (3 per cell)
};

/// Every user-facing odometry option, each once, with its flat name (unique in the config:
/// `Odometry(max_bases=5)`) and doc: the bindings' Python class, options table and dict parser,
/// the Python dataclass, YAML file and CLI flags all come from this list. T_world_first is a
/// pose, not a setting, and is passed on its own.
template <class V>
void visit_options(OdometryConfig& c, V&& v) {
  v("engine", c.engine, "NN engine (lidarnn.nn.ENGINES)");
  v("combined_engine", c.combined_engine,
    "one engine over all bases (else one per base, answers merged)");
  v("threads", c.threads,
    "threads of a frame's match; above 1 the pipeline reads the next frame meanwhile");
  cache::visit_options(c.cache, v);
  icp::visit_options(c.icp, v);
  nn::visit_options(c.nn, v);
  v("voxel_m", c.voxel_m, "query subsampling: one point per voxel of this edge, m (0: all)");
  v("base_voxel_m", c.base_voxel_m, "base thinning: one searched point per voxel, m (0: all)");
  v("thin_bases_together", c.thin_bases_together,
    "a world voxel an older base searches is not searched in a newer one");
  v("min_range_m", c.min_range_m, "query points nearer than this are not used, m");
  v("max_range_m", c.max_range_m, "query points farther than this are not used, m");
  v("deskew", c.deskew, "undo the motion within the sweep (per-point stamps)");
  v("initial_threshold_m", c.initial_threshold_m,
    "first coarse cut-off before prediction errors are known, m");
  v("coarse_stride", c.coarse_stride, "coarse stages match every n-th query point");
  v("first_prediction_trial", c.first_prediction_trial,
    "3rd frame: the fine stage alone first, kept if near the prediction");
  v("ref_range_m", c.ref_range_m, "a rotation error counts as the shift it causes this far, m");
  v("base_min_translation_m", c.base_min_translation_m,
    "a frame becomes a base after this much translation from the newest base, m");
  v("base_min_rotation_deg", c.base_min_rotation_deg, "... or this much rotation, deg");
  v("base_min_inlier_fraction", c.base_min_inlier_fraction,
    "... if its match used at least this share of its queries");
  v("include_incomplete", c.include_incomplete,
    "register partial revolutions too (else skipped, flagged)");
}

class Odometry {
 public:
  explicit Odometry(OdometryConfig cfg);
  // a rebuild in flight refers to this object
  Odometry(const Odometry&) = delete;
  Odometry& operator=(const Odometry&) = delete;
  /// Registers one frame. T_guess (optional): its pose T_world_sensor at the frame's stamp
  /// from another source (wheel odometry, an IMU), which replaces the constant-velocity
  /// prediction, and on the first frame T_world_first. It is treated like a prediction: until
  /// a prediction error has been measured, the last stage alone is tried from it first (see
  /// first_prediction_trial), so a good guess saves the second frame its coarse stages.
  /// Throws lidarnn::Error, before any state changes, if it is not a finite rigid transform.
  FrameResult register_frame(const FrameView& f, const Eigen::Isometry3d* T_guess = nullptr);
  const OdometryConfig& config() const { return cfg_; }
  /// Each FrameResult also keeps its final match's queries and their answers (FrameResult's
  /// query_* and base_frames): what a viewer shows; off by default (memory grows with them).
  void keep_query_details(bool on) { keep_details_ = on; }
  cache::CacheStats cache_stats() const { return cache_.stats(); }
  /// every registered frame's pose at its stamp (FrameResult::T_world_sensor; skipped
  /// incomplete frames have none)
  const std::vector<Eigen::Isometry3d>& poses() const { return motion_.reported(); }

 private:
  FrameResult skip_incomplete(const FrameView& f, const Eigen::Isometry3d* T_guess) const;
  void check_budget(const FrameView& f) const;
  // why the frame cannot be matched against the bases (null: it can)
  const char* grid_problem(const FrameView& f) const;
  // flags the frame: it gets the predicted pose, which the motion model goes on from
  FrameResult flag(FrameResult& result, const FrameTime& t, const Eigen::Isometry3d& T_pred,
                   const std::string& why);
  // the frame's points, deskewed when `deskew` (over the whole grid, so the cache keeps the
  // corrected frame as a base)
  const float* deskewed(const FrameView& f, const FrameTime& t, const Eigen::Isometry3d& T_pred,
                        bool deskew, FrameResult& result);
  int cache_frame(const FrameView& f, const float* xyz, FrameResult& result);
  const std::vector<double>& query_points(const FrameView& f, const float* xyz,
                                          FrameResult& result);
  FrameResult found_world(int slot, const FrameTime& t, const Eigen::Isometry3d& T,
                          FrameResult& result);
  void sync_engines(FrameResult& result);
  // with threads > 1, the rebuild over changed bases on a helper (the next sync waits for it)
  void start_rebuild();
  // the coarse-to-fine match from T_pred (the first-prediction trial, then the stages)
  icp::IcpResult match(const std::vector<double>& query, const Eigen::Isometry3d& T_pred,
                       bool predicted, FrameResult& result);
  void select_coarse(const std::vector<double>& query, size_t stages);
  icp::IcpResult run_icp(const std::vector<double>& query, bool coarse,
                         const Eigen::Isometry3d& T_start, double th, int max_iterations,
                         FrameResult& result);
  // the registered frame's reference pose, appended to the trajectory
  Eigen::Isometry3d settle_pose(const icp::IcpResult& r, const FrameTime& t, int slot, bool deskew,
                                FrameResult& result);
  Eigen::Isometry3d settle_first_interval(const Eigen::Isometry3d& T_stamp, const FrameTime& t,
                                          int slot, FrameResult& result);
  void deskew_slot(int slot, const Eigen::Isometry3d& delta, double interval_ns,
                   int64_t ref_offset_ns, const Eigen::Isometry3d* T_world_ref = nullptr);

  OdometryConfig cfg_;
  cache::FrameCache cache_;
  MotionModel motion_;
  Preprocessor preprocess_;
  CutoffSchedule schedule_;
  BasePolicy bases_;
  EngineSet engines_;
  icp::SearchFn search_;  // engines_.search
  // across the stages of one subset: same points, same engine; per frame (reset there),
  // members for their memory
  icp::SearchState search_state_, coarse_state_;
  std::vector<double> coarse_query_;  // the coarse stages' points
  double rebuild_ms_ = 0;             // what the rebuild in flight took
  bool keep_details_ = false;         // keep_query_details
  nn::Task rebuild_;                  // last: destroyed (waited for) first
};

}  // namespace lidarnn::odometry
