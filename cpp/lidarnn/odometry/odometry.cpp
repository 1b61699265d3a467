#include "lidarnn/odometry/odometry.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "lidarnn/error.hpp"
#include "lidarnn/icp/transform.hpp"

namespace lidarnn::odometry {

namespace {
using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
}  // namespace

namespace {

/// Every option in range before anything runs: a bad one is a clear error at construction,
/// never a silent no-op (a range gate that keeps nothing) or a failure frames later.
void check_config(const OdometryConfig& c) {
  const auto bad = [](const std::string& why) { throw Error("odometry: " + why); };
  try {
    nn::find_engine(c.engine);
  } catch (const Error& e) {
    bad(e.what());
  }
  const auto positive = [&](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v)) bad(std::string(name) + " must be finite and > 0");
  };
  const auto non_negative = [&](double v, const char* name) {
    if (!(v >= 0) || !std::isfinite(v)) bad(std::string(name) + " must be finite and >= 0");
  };
  non_negative(c.voxel_m, "voxel_m");
  non_negative(c.base_voxel_m, "base_voxel_m");
  non_negative(c.min_range_m, "min_range_m");
  positive(c.max_range_m, "max_range_m");
  if (!(c.min_range_m < c.max_range_m))
    bad("min_range_m (" + std::to_string(c.min_range_m) + ") must be below max_range_m (" +
        std::to_string(c.max_range_m) + "): no point would be used");
  positive(c.initial_threshold_m, "initial_threshold_m");
  positive(c.ref_range_m, "ref_range_m");
  non_negative(c.base_min_translation_m, "base_min_translation_m");
  non_negative(c.base_min_rotation_deg, "base_min_rotation_deg");
  if (!(c.base_min_inlier_fraction >= 0 && c.base_min_inlier_fraction <= 1))
    bad("base_min_inlier_fraction must be in [0, 1]");
  if (c.coarse_stride < 1) bad("coarse_stride must be >= 1");
  if (c.cache.max_bases < 1 || c.cache.max_bases > kMaxBases)
    bad("max_bases must be in 1.." + std::to_string(kMaxBases));
  if (!c.T_world_first.matrix().allFinite()) bad("the first pose is not finite");
  positive(c.icp.max_correspondence_m, "max_correspondence_m");
  positive(c.icp.kernel_scale_m, "kernel_scale_m");
  positive(c.icp.converged_rotation_rad, "converged_rotation_rad");
  positive(c.icp.converged_translation_m, "converged_translation_m");
  non_negative(c.nn.nnt_m, "nnt_m");
  if (c.icp.max_iterations < 1) bad("max_iterations must be >= 1");
  if (c.icp.min_correspondences < 1) bad("min_correspondences must be >= 1");
  if (c.nn.lookahead < 0) bad("lookahead must be >= 0");
  if (c.threads < 1 || c.threads > nn::kMaxQueryThreads)
    bad("threads must be in 1.." + std::to_string(nn::kMaxQueryThreads));
}

Preprocessor::Options preprocess_options(const OdometryConfig& c) {
  return {c.voxel_m, c.min_range_m, c.max_range_m, c.threads};
}
CutoffSchedule::Options schedule_options(const OdometryConfig& c) {
  return {c.initial_threshold_m, c.icp.max_correspondence_m, c.ref_range_m,
          c.first_prediction_trial};
}
BasePolicy::Options base_options(const OdometryConfig& c) {
  return {c.base_min_translation_m, c.base_min_rotation_deg, c.base_min_inlier_fraction};
}
EngineSet::Options engine_options(const OdometryConfig& c) {
  return {c.engine, c.combined_engine, c.base_voxel_m, c.thin_bases_together, c.nn, c.threads};
}

// The search runs on the odometry's threads.
OdometryConfig with_threads(OdometryConfig c) {
  c.icp.threads = c.threads;
  return c;
}

}  // namespace

Odometry::Odometry(OdometryConfig cfg)
    : cfg_(with_threads(std::move(cfg))),
      cache_(cfg_.cache),
      motion_(cfg_.T_world_first),
      preprocess_(preprocess_options(cfg_)),
      schedule_(schedule_options(cfg_)),
      bases_(base_options(cfg_)),
      engines_(engine_options(cfg_)),
      search_([this](const double* q, size_t n, const nn::QueryOptions& qo, nn::QueryResult& res) {
        engines_.search(q, n, qo, res);
      }) {
  check_config(cfg_);
}

FrameResult Odometry::register_frame(const FrameView& f, const Eigen::Isometry3d* T_guess) {
  if (T_guess != nullptr)
    if (const char* why = icp::rigid_violation(T_guess->matrix()))
      throw Error(std::string("odometry: the pose guess ") + why);
  if (!f.complete && !cfg_.include_incomplete) return skip_incomplete(f, T_guess);
  FrameResult result;
  result.frame_index = f.index;
  result.stamp_ns = f.stamp_ns;
  const FrameTime t = motion_.frame_time(f, cfg_.deskew && f.shaped);
  const Eigen::Isometry3d T_pred = motion_.prediction(t, T_guess);
  const bool predicted = motion_.predicts(T_guess != nullptr);
  if (const char* why = grid_problem(f)) return flag(result, t, T_pred, why);

  const bool deskew = cfg_.deskew && t.interval_ns > 0;
  const float* xyz = deskewed(f, t, T_pred, deskew, result);
  if (keep_details_) result.deskewed_xyz_m.assign(xyz, xyz + 3 * f.cells());
  const int slot = cache_frame(f, xyz, result);
  if (slot < 0) return flag(result, t, T_pred, "frame cache is full");
  const std::vector<double>& query = query_points(f, xyz, result);
  if (!bases_.have_base()) return found_world(slot, t, T_pred, result);

  sync_engines(result);
  const icp::IcpResult r = match(query, T_pred, predicted, result);
  if (r.failure.empty() && predicted) schedule_.record(T_pred, r.T_world_sensor);
  if (!r.failure.empty()) {
    cache_.clear(slot);
    return flag(result, t, T_pred, r.failure);
  }
  const Eigen::Isometry3d T_ref = settle_pose(r, t, slot, deskew, result);
  const auto t0 = Clock::now();
  result.base = bases_.settle(cache_, engines_, slot, T_ref, result.queries, r.correspondences);
  result.cache_ms += ms_since(t0);
  start_rebuild();
  return result;
}

// No state changes: the frame is not cached, not a base, and its pose does not feed the motion.
FrameResult Odometry::skip_incomplete(const FrameView& f, const Eigen::Isometry3d* T_guess) const {
  FrameResult result;
  result.frame_index = f.index;
  result.stamp_ns = f.stamp_ns;
  result.ok = false;
  result.flag = "incomplete revolution: skipped (include_incomplete registers it)";
  result.T_world_sensor = T_guess != nullptr ? *T_guess : motion_.predict(f.stamp_ns);
  return result;
}

// The cache must hold the bases and the frame being matched; with fewer slots it would never
// evict and flag every frame "full" (22 of 25 on a budget of 3 slots): an error at the start.
void Odometry::check_budget(const FrameView& f) const {
  const size_t slot = cache::FrameCache::slot_bytes(f.rings, f.columns);
  const size_t need = static_cast<size_t>(cfg_.cache.max_bases) + 1;
  if (cfg_.cache.budget_bytes / slot < need)
    throw Error("odometry: the frame cache budget of " + std::to_string(cfg_.cache.budget_bytes) +
                " bytes holds " + std::to_string(cfg_.cache.budget_bytes / slot) +
                " slots of this " + std::to_string(f.rings) + " x " + std::to_string(f.columns) +
                " grid (" + std::to_string(slot) + " bytes each); max_bases + 1 = " +
                std::to_string(need) + " are needed (the bases and the frame being matched)");
}

const char* Odometry::grid_problem(const FrameView& f) const {
  if (!f.shaped) return "frame grid arrays are inconsistent";
  if (!f.any_valid()) return "frame has no valid cell";
  if (!bases_.have_base()) check_budget(f);
  if (bases_.have_base() && (f.rings != cache_.rings() || f.columns != cache_.columns()))
    return "frame grid differs from the base frames'";
  return nullptr;
}

FrameResult Odometry::flag(FrameResult& result, const FrameTime& t, const Eigen::Isometry3d& T_pred,
                           const std::string& why) {
  result.ok = false;
  result.flag = why;
  result.T_world_sensor = motion_.at_stamp(T_pred, t);
  motion_.push(T_pred, t, result.T_world_sensor);
  return result;
}

const float* Odometry::deskewed(const FrameView& f, const FrameTime& t,
                                const Eigen::Isometry3d& T_pred, bool deskew, FrameResult& result) {
  const auto t0 = Clock::now();
  const float* xyz = deskew ? preprocess_.deskew(f, t, motion_.interval_motion(T_pred)) : f.xyz_m;
  result.deskew_ms += ms_since(t0);
  return xyz;
}

int Odometry::cache_frame(const FrameView& f, const float* xyz, FrameResult& result) {
  const auto t0 = Clock::now();
  const int slot = cache_.write(f, xyz);
  result.cache_ms += ms_since(t0);
  return slot;
}

const std::vector<double>& Odometry::query_points(const FrameView& f, const float* xyz,
                                                  FrameResult& result) {
  const auto t0 = Clock::now();
  const std::vector<double>& query = preprocess_.query_points(f, xyz);
  result.subsample_ms += ms_since(t0);
  result.queries = query.size() / 3;
  return query;
}

// The first frame defines the world (its pose at its stamp) and is the first base.
FrameResult Odometry::found_world(int slot, const FrameTime& t, const Eigen::Isometry3d& T,
                                  FrameResult& result) {
  rebuild_.wait();  // the engines are touched here before any sync
  result.T_world_sensor = T;
  bases_.found_world(cache_, engines_, slot, T);
  result.base = true;
  motion_.push_first(T, t);
  return result;
}

void Odometry::sync_engines(FrameResult& result) {
  if (rebuild_.pending()) {
    rebuild_.wait();
    result.build_ms += rebuild_ms_;  // the rebuild's own time, whichever thread ran it
  }
  const auto t0 = Clock::now();
  if (engines_.sync(cache_)) result.build_ms += ms_since(t0);
}

// The engines over the bases this frame left, built while the caller goes on to the next frame
// (reading, deskew, cache, subsample: none of it touches the engines): the rebuild is what the
// next frame's sync would do, over the same bases (writing a frame into the cache changes no
// base), so the results are the same. The cache is safe to read while a frame is written.
void Odometry::start_rebuild() {
  if (cfg_.threads < 2 || !engines_.stale(cache_)) return;
  rebuild_ms_ = 0;
  rebuild_ = nn::Task([this] {
    const auto t0 = Clock::now();
    engines_.sync(cache_);
    rebuild_ms_ = ms_since(t0);
  });
}

icp::IcpResult Odometry::match(const std::vector<double>& query, const Eigen::Isometry3d& T_pred,
                               bool predicted, FrameResult& result) {
  const std::vector<double> stages = schedule_.stages();
  select_coarse(query, stages.size());
  search_state_.reset();
  coarse_state_.reset();
  icp::IcpResult r;
  bool trial_kept = false;
  if (schedule_.trial(predicted, stages.size())) {
    // a good prediction converges in 3-5 iterations (measured on the simulated drives); a trial
    // still moving after 8 has gone wrong (a sudden stop: 14 iterations before it was rejected)
    r = run_icp(query, false, T_pred, cfg_.icp.max_correspondence_m,
                std::min(cfg_.icp.max_iterations, 8), result);
    trial_kept = schedule_.keep_trial(r, T_pred);
    if (!trial_kept) search_state_.reset();  // the stages start afresh
  }
  Eigen::Isometry3d T = T_pred;
  for (size_t si = 0; si < stages.size() && !trial_kept; ++si) {
    const bool coarse = si + 1 < stages.size() && !coarse_query_.empty();
    r = run_icp(query, coarse, T, stages[si], cfg_.icp.max_iterations, result);
    // a subset can fail where every point would not (too few correspondences where the scan
    // overlaps the bases little: measured on a 20 m/s drive leaving the scene): that stage again
    // with every point, and the coarse stages after it too
    if (coarse && !r.failure.empty()) {
      coarse_query_.clear();
      r = run_icp(query, false, T, stages[si], cfg_.icp.max_iterations, result);
    }
    if (!r.failure.empty()) break;
    T = r.T_world_sensor;
  }
  result.converged = r.converged;
  result.correspondences = r.correspondences;
  result.rmse_m = r.rmse_m;
  result.nn_dist_m = r.nn_dist_m;
  if (keep_details_) {
    result.query_xyz_m.assign(query.begin(), query.end());
    result.query_base = r.query_base;
    result.query_computations = r.query_computations;
    result.query_dist_m = r.query_dist_m;
    result.base_frames = engines_.base_frames();
  }
  return r;
}

// The coarse stages' points: every coarse_stride-th query (the queries are in scan order, one
// per voxel, so these still cover the whole scan); all of them where that would leave few (a
// sparse scene: a coarse stage must not fail for want of correspondences).
void Odometry::select_coarse(const std::vector<double>& query, size_t stages) {
  const size_t queries = query.size() / 3;
  const size_t stride = static_cast<size_t>(cfg_.coarse_stride);
  const size_t min_coarse =
      std::max<size_t>(64, 2 * static_cast<size_t>(std::max(0, cfg_.icp.min_correspondences)));
  coarse_query_.clear();
  if (stages > 1 && stride > 1 && queries / stride >= min_coarse)
    for (size_t i = 0; i < queries; i += stride)
      coarse_query_.insert(coarse_query_.end(), query.begin() + 3 * i, query.begin() + 3 * i + 3);
}

// One ICP run from T_start at cut-off th, its counts and times into result.
icp::IcpResult Odometry::run_icp(const std::vector<double>& query, bool coarse,
                                 const Eigen::Isometry3d& T_start, double th, int max_iterations,
                                 FrameResult& result) {
  icp::IcpOptions o = cfg_.icp;
  o.keep_query_details = keep_details_ && !coarse;  // the final match is never a coarse stage
  o.max_correspondence_m = th;
  o.kernel_scale_m = std::max(cfg_.icp.kernel_scale_m, th / 3.0);
  o.max_iterations = max_iterations;
  const std::vector<double>& points = coarse ? coarse_query_ : query;
  icp::IcpResult r =
      icp::register_points(search_, engines_.targets(), points.data(), points.size() / 3, T_start,
                           o, coarse ? &coarse_state_ : &search_state_);
  result.iterations += r.iterations;
  result.computations += r.computations;
  result.transform_ms += r.transform_ms;
  result.search_ms += r.search_ms;
  result.solve_ms += r.solve_ms;
  return r;
}

Eigen::Isometry3d Odometry::settle_pose(const icp::IcpResult& r, const FrameTime& t, int slot,
                                        bool deskew, FrameResult& result) {
  Eigen::Isometry3d T_ref = r.T_world_sensor;
  if (deskew && motion_.frames() == 1) {
    T_ref = settle_first_interval(r.T_world_sensor, t, slot, result);
    result.T_world_sensor = r.T_world_sensor;
  } else {
    result.T_world_sensor = motion_.at_stamp(T_ref, t);
  }
  motion_.push(T_ref, t, result.T_world_sensor);
  return T_ref;
}

// The first interval: T_stamp is the second frame's pose at its stamp. Now the reference poses
// (the first frame's stamp pose moved to the middle of its sweep, the second by the same motion),
// and both frames deskewed to them, so every base is corrected.
Eigen::Isometry3d Odometry::settle_first_interval(const Eigen::Isometry3d& T_stamp,
                                                  const FrameTime& t, int slot,
                                                  FrameResult& result) {
  Eigen::Isometry3d delta;
  const Eigen::Isometry3d T_ref0 = motion_.settle_first(T_stamp, t.interval_ns, delta);
  const auto t0 = Clock::now();
  deskew_slot(bases_.world_slot(), delta, t.interval_ns, motion_.first_ref_offset_ns(), &T_ref0);
  deskew_slot(slot, delta, t.interval_ns, t.ref_ns - t.stamp_ns);
  result.deskew_ms += ms_since(t0);
  bases_.move_newest(T_ref0);
  return T_ref0 * delta;
}

void Odometry::deskew_slot(int slot, const Eigen::Isometry3d& delta, double interval_ns,
                           int64_t ref_offset_ns, const Eigen::Isometry3d* T_world_ref) {
  if (slot < 0 || !(cache_.marks(slot) & cache::kData)) return;
  const float* xyz = nullptr;
  {
    const cache::FrameCache::Pin pin = cache_.pin(slot);
    const cache::SlotData& d = pin.data();
    xyz = preprocess_.deskew_grid(d.xyz_m.data(), d.dt_ns.data(), d.dt_ns.size(), delta,
                                  interval_ns, ref_offset_ns);
  }
  cache_.replace_points(slot, xyz, T_world_ref);
  engines_.forget(slot);
}

}  // namespace lidarnn::odometry
