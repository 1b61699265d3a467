// The odometry loop of the paper's system, one frame at a time:
//   cache (write the frame) -> predict (constant velocity) -> deskew (optional) -> query points
//   (voxel subsample) -> transform + search + solve (ICP over an engine of issue B) -> base
//   decision (mark Base, or clear the slot) -> rebuild the engine when the bases changed.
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
#include "lidarnn/nn/buffer.hpp"
#include "lidarnn/nn/engine.hpp"

namespace lidarnn::odometry {

/// The most base frames an odometry searches (the paper's n is 5).
inline constexpr int kMaxBases = 64;

struct OdometryConfig {
  std::string engine = "exact";  ///< a name of nn::engine_names() (nn/registry.cpp)
  /// One engine over all bases, rebuilt when they change (fewer computations per query: the
  /// best so far in one base prunes the others), or one engine per base (a new base costs one
  /// base's build; answers merged by nn::query_merged). Same results either way.
  bool combined_engine = true;
  cache::CacheConfig cache;
  icp::IcpOptions icp;
  nn::BuildOptions nn{0.2, 50};  ///< the engine's build parameters (the paper engine's NNT)
  double voxel_m = 1.0;          ///< query subsampling: one point per voxel (0: every point)
  /// Base thinning: the engine searches one point per voxel of this edge in each base frame
  /// (the first in scan order; the cache keeps the whole frame, normals come from all of it).
  /// 0: every valid point, as the paper stores them.
  double base_voxel_m = 0.2;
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
  /// icp.max_correspondence_m of the prediction (see register_frame); false: the stages from
  /// initial_threshold_m, as for the second frame.
  bool first_prediction_trial = true;
  double ref_range_m = 20.0;  ///< a rotation error counts as the shift it causes this far out
  // base decision (after a frame is registered)
  /// Translation from the newest base, or (next) rotation from it, that makes a candidate.
  /// 1 m: with 2 m the 20-frame simulated streets came out faster and more accurate (ATE 3.4 mm
  /// against 4.6 and 3.8 mm at 5 and 10 m/s), but a 30-frame 20 m/s, 30 deg/s drive was lost
  /// past its 20th frame (6.8 m ATE, 9 frames flagged; 18 mm with 1 m; a test now).
  double base_min_translation_m = 1.0;
  double base_min_rotation_deg = 5.0;
  double base_min_inlier_fraction = 0.2;  ///< and the match must have used this many queries
  Eigen::Isometry3d T_world_first = Eigen::Isometry3d::Identity();  ///< pose of the first frame
  /// Register frames that do not cover a revolution (Frame::complete false: a capture's partial
  /// first and last sweeps). Off: such a frame is skipped (flagged, given the predicted pose)
  /// and never becomes the world or a base: a partial first sweep made the base of a static
  /// VLP-16 capture, which the next frames then matched 0.8 m off and diverged from.
  bool include_incomplete = false;
};

struct FrameReport {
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
};

class Odometry {
 public:
  explicit Odometry(OdometryConfig cfg);
  /// Registers one frame. T_guess (optional): its pose T_world_sensor at the frame's stamp
  /// from another source (wheel odometry, an IMU), which replaces the constant-velocity
  /// prediction, and on the first frame T_world_first. It is treated like a prediction: until
  /// a prediction error has been measured, the last stage alone is tried from it first (see
  /// first_prediction_trial), so a good guess saves the second frame its coarse stages.
  /// Throws lidarnn::Error, before any state changes, if it is not a finite rigid transform.
  FrameReport register_frame(const Frame& f, const Eigen::Isometry3d* T_guess = nullptr);
  const OdometryConfig& config() const { return cfg_; }
  cache::CacheStats cache_stats() const { return cache_.stats(); }
  /// every registered frame's pose at its stamp (FrameReport::T_world_sensor; skipped
  /// incomplete frames have none)
  const std::vector<Eigen::Isometry3d>& poses() const { return reported_; }

 private:
  FrameReport skip_incomplete(const Frame& f, const Eigen::Isometry3d* T_guess) const;
  void check_budget(const Frame& f) const;
  void sync_bases(FrameReport& rep);
  Eigen::Isometry3d predict(int64_t stamp_ns) const;
  // a pose at the frame's stamp moved to its reference time, on the constant twist from the
  // last reference pose
  Eigen::Isometry3d at_reference(const Eigen::Isometry3d& T_stamp, int64_t stamp_ns,
                                 int64_t ref_ns) const;
  void deskew_slot(int slot, const Eigen::Isometry3d& delta, double interval_ns,
                   int64_t ref_offset_ns, const Eigen::Isometry3d* T_world_ref = nullptr);
  void mark_base(int slot);

  OdometryConfig cfg_;
  cache::FrameCache cache_;
  // Per base frame: its normals and (per-base layout) its engine; in the combined layout one
  // engine over all of them answers, in base order, so results are the same.
  struct BaseEngine {
    int slot = -1;
    int64_t frame_index = -1;  // with the slot: a reused slot is another frame
    uint64_t key = 0;          // this content (points, pose) for the engine's reuse across rebuilds
    std::unique_ptr<nn::Engine> engine;
    nn::Buffer<float>
        normal_sensor;              // the frame's normals (sensor frame; ICP rotates those it uses)
    std::vector<uint8_t> searched;  // the cells the engine searches (valid, one per base voxel)
  };
  std::vector<BaseEngine> engines_;  // oldest frame first, as the cache pins them
  // the searched cells of frames marked Base since the last sync_bases (their normals are
  // computed there only)
  struct PendingThin {
    int slot = -1;
    int64_t frame_index = -1;
    std::vector<uint8_t> cells;
  };
  std::vector<PendingThin> thin_;
  std::vector<icp::TargetBase> targets_;
  std::vector<const nn::Engine*> engine_ptrs_;
  std::unique_ptr<nn::Engine> combined_;
  uint64_t engine_generation_ = ~uint64_t{0};
  uint64_t next_key_ = 1;
  nn::QueryResult part_;
  icp::SearchState search_state_,
      coarse_state_;  // per frame (reset there); members for their memory
  // the poses at each frame's reference time (the middle of its sweep when deskewing, else its
  // stamp), and those times: what prediction, deskew and the bases use
  std::vector<Eigen::Isometry3d> poses_;
  std::vector<int64_t> stamps_;
  std::vector<Eigen::Isometry3d> reported_;  // at the frames' stamps
  int64_t first_ref_offset_ns_ = 0;          // the first frame's reference time - its stamp
  Eigen::Isometry3d T_newest_base_ = Eigen::Isometry3d::Identity();
  bool have_base_ = false;
  int first_slot_ = -1;
  double motion_sigma_m_;               // RMS of recent prediction errors (exponential average)
  bool have_prediction_error_ = false;  // an extrapolation was measured (motion_sigma_m_ is real)
  // scratch
  std::vector<float> grid_;
  std::vector<double> s_, deskewed_, pts_, query_, coarse_query_;
};

/// One point per voxel of edge voxel_m (the first in the input order); n x 3 in and out.
std::vector<double> voxel_subsample(const double* p, size_t n, double voxel_m);
/// The valid cells of an organized frame (xyz_m: cells x 3) that are the first in scan order of
/// their voxel of edge voxel_m (0: every valid finite cell).
std::vector<uint8_t> voxel_thin(const float* xyz_m, const uint8_t* valid, size_t cells,
                                double voxel_m);

}  // namespace lidarnn::odometry
