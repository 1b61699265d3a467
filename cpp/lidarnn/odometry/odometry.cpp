#include "lidarnn/odometry/odometry.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "lidarnn/error.hpp"
#include "lidarnn/icp/transform.hpp"
#include "lidarnn/nn/buffer.hpp"

namespace lidarnn::odometry {

namespace {
using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
double rotation_deg(const Eigen::Isometry3d& T) {
  return Eigen::AngleAxisd(T.rotation()).angle() * 180.0 / M_PI;
}
// The middle of a frame's sweep: halfway between its earliest and latest point stamps (the
// frame stamp if no valid cell has one).
int64_t sweep_middle(const Frame& f) {
  int64_t lo = INT64_MAX, hi = INT64_MIN;
  for (size_t c = 0; c < f.first.stamp_ns.size(); ++c) {
    const int64_t st = f.first.stamp_ns[c];
    if (!f.first.valid[c] || st == 0) continue;
    lo = std::min(lo, st);
    hi = std::max(hi, st);
  }
  return lo > hi ? f.stamp_ns : lo + (hi - lo) / 2;
}
}  // namespace

namespace {
// The voxels seen so far, as an open-addressing set of keys (a std::unordered_set allocated a
// node per voxel: a third of the subsampling stage); keys use 63 bits, so all-ones marks an
// empty slot.
class VoxelSet {
 public:
  VoxelSet(size_t max_points, double voxel_m) : inv_(1.0 / voxel_m) {
    while (cap_ < 2 * max_points) cap_ *= 2;
    table_.assign(cap_, kEmpty);
    shift_ = 64 - __builtin_ctzll(cap_);
  }
  /// true if the voxel of (x, y, z) was not seen before (and marks it seen)
  bool insert(double x, double y, double z) {
    // 21 bits per axis: +-1e6 voxels, far beyond any sensor's range at a sensible voxel size
    uint64_t key = 0;
    for (const double v : {x, y, z}) {
      const int64_t c = static_cast<int64_t>(std::floor(v * inv_)) + (1 << 20);
      key = (key << 21) | (static_cast<uint64_t>(c) & 0x1FFFFF);
    }
    size_t h = static_cast<size_t>((key * 0x9E3779B97F4A7C15ull) >> shift_);
    while (table_[h] != kEmpty && table_[h] != key) h = (h + 1) & (cap_ - 1);
    if (table_[h] == key) return false;
    table_[h] = key;
    return true;
  }

 private:
  static constexpr uint64_t kEmpty = ~uint64_t{0};
  double inv_;
  size_t cap_ = 16;
  int shift_ = 0;
  nn::Buffer<uint64_t> table_;  // recycled: a fresh table every frame was page-faulted anew
};
}  // namespace

std::vector<double> voxel_subsample(const double* p, size_t n, double voxel_m) {
  std::vector<double> out;
  if (!(voxel_m > 0)) {
    out.assign(p, p + 3 * n);
    return out;
  }
  VoxelSet seen(n, voxel_m);
  out.reserve(3 * n);
  for (size_t i = 0; i < n; ++i)
    if (seen.insert(p[3 * i], p[3 * i + 1], p[3 * i + 2]))
      out.insert(out.end(), p + 3 * i, p + 3 * i + 3);
  return out;
}

std::vector<uint8_t> voxel_thin(const float* xyz_m, const uint8_t* valid, size_t cells,
                                double voxel_m) {
  std::vector<uint8_t> keep(valid, valid + cells);
  if (!(voxel_m > 0)) return keep;
  VoxelSet seen(cells, voxel_m);
  for (size_t c = 0; c < cells; ++c)
    if (keep[c]) {
      const float* p = xyz_m + 3 * c;
      keep[c] = nn::finite3(p) && seen.insert(p[0], p[1], p[2]);
    }
  return keep;
}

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
  if (c.icp.threads < 1 || c.icp.threads > nn::kMaxQueryThreads)
    bad("threads must be in 1.." + std::to_string(nn::kMaxQueryThreads));
}

}  // namespace

Odometry::Odometry(OdometryConfig cfg)
    : cfg_(std::move(cfg)), cache_(cfg_.cache), motion_sigma_m_(cfg_.initial_threshold_m / 3.0) {
  check_config(cfg_);
}

Eigen::Isometry3d Odometry::predict(int64_t stamp_ns) const {
  const size_t n = poses_.size();
  if (n == 0) return cfg_.T_world_first;
  if (n == 1) return poses_[0];
  const double dt_prev = double(stamps_[n - 1] - stamps_[n - 2]) * 1e-9;
  const double dt_next = double(stamp_ns - stamps_[n - 1]) * 1e-9;
  return icp::predict_constant_velocity(poses_[n - 2], poses_[n - 1], dt_prev, dt_next);
}

Eigen::Isometry3d Odometry::at_reference(const Eigen::Isometry3d& T_stamp, int64_t stamp_ns,
                                         int64_t ref_ns) const {
  // until a motion is known the reference poses are the stamps' (register_frame)
  if (poses_.size() < 2 || ref_ns == stamp_ns || stamp_ns <= stamps_.back()) return T_stamp;
  const Eigen::Isometry3d& P = poses_.back();
  const double s = double(ref_ns - stamps_.back()) / double(stamp_ns - stamps_.back());
  return Eigen::Isometry3d(P * icp::se3_interpolate(P.inverse() * T_stamp, s));
}

void Odometry::sync_bases(FrameReport& rep) {
  const auto t0 = Clock::now();
  const std::vector<cache::FrameCache::Pin> pins = cache_.pin_bases();
  std::vector<BaseEngine> next;
  for (const auto& pin : pins) {
    auto it = std::find_if(engines_.begin(), engines_.end(), [&](const BaseEngine& e) {
      return e.slot == pin.slot() && e.frame_index == pin.data().frame_index;
    });
    if (it != engines_.end()) {
      next.push_back(std::move(*it));
      continue;
    }
    const cache::SlotData& d = pin.data();
    BaseEngine e;
    e.slot = pin.slot();
    e.frame_index = d.frame_index;
    e.key = next_key_++;
    // the cells marked at mark_base (their normals were computed), else (points replaced since)
    // anew
    auto th = std::find_if(thin_.begin(), thin_.end(), [&](const PendingThin& t) {
      return t.slot == pin.slot() && t.frame_index == d.frame_index;
    });
    e.searched = th != thin_.end() ? std::move(th->cells)
                                   : voxel_thin(d.xyz_m.data(), d.valid.data(), d.valid.size(),
                                                cfg_.base_voxel_m);
    nn::BaseFrameView v;
    v.rings = cache_.rings();
    v.columns = cache_.columns();
    v.xyz_m = d.xyz_m.data();
    v.valid = e.searched.data();
    v.T_world_base = d.T_world_sensor;
    v.key = e.key;
    if (!cfg_.combined_engine)
      e.engine =
          std::make_unique<nn::Engine>(cfg_.engine, std::vector<nn::BaseFrameView>{v}, cfg_.nn);
    e.normal_sensor.assign(d.normal.begin(), d.normal.end());
    next.push_back(std::move(e));
  }
  engines_ = std::move(next);
  thin_.clear();  // taken above, or of frames no longer bases
  targets_.clear();
  engine_ptrs_.clear();
  if (cfg_.combined_engine) {
    // one engine over every base, rebuilt when they change; what it prepared for the bases it
    // keeps (world points, leaves) is reused by key
    std::vector<nn::BaseFrameView> views;
    for (size_t b = 0; b < pins.size(); ++b) {
      const cache::SlotData& d = pins[b].data();
      views.push_back({cache_.rings(), cache_.columns(), d.xyz_m.data(),
                       engines_[b].searched.data(), d.T_world_sensor, engines_[b].key});
    }
    combined_ = std::make_unique<nn::Engine>(cfg_.engine, views, cfg_.nn, combined_.get());
  }
  for (size_t b = 0; b < engines_.size(); ++b) {
    const BaseEngine& e = engines_[b];
    if (e.engine) engine_ptrs_.push_back(e.engine.get());
    // the engine's own copy of the frame (the pins go at the end of this function)
    const nn::Base& base = e.engine ? e.engine->bases().base(0) : combined_->bases().base(b);
    targets_.push_back({base.xyz_m.data(), base.T_world_base, nullptr, e.normal_sensor.data()});
  }
  rep.build_ms += ms_since(t0);
}

void Odometry::mark_base(int slot) {
  // the cells the engine will search, from the points the slot holds; only they need normals
  PendingThin t;
  {
    const cache::FrameCache::Pin pin = cache_.pin(slot);
    const cache::SlotData& d = pin.data();
    t = {slot, d.frame_index,
         voxel_thin(d.xyz_m.data(), d.valid.data(), d.valid.size(), cfg_.base_voxel_m)};
  }
  cache_.mark_base(slot, t.cells.data());
  thin_.push_back(std::move(t));
}

void Odometry::deskew_slot(int slot, const Eigen::Isometry3d& delta, double interval_ns,
                           int64_t ref_offset_ns, const Eigen::Isometry3d* T_world_ref) {
  if (slot < 0 || !(cache_.marks(slot) & cache::kData)) return;
  std::vector<float> raw;
  std::vector<double> s;
  {
    const cache::FrameCache::Pin pin = cache_.pin(slot);
    raw = pin.data().xyz_m;
    s.resize(pin.data().dt_ns.size());
    for (size_t c = 0; c < s.size(); ++c)
      s[c] = double(pin.data().dt_ns[c] - ref_offset_ns) / interval_ns;
  }
  std::vector<double> out(raw.size());
  icp::deskew(delta, s.data(), raw.data(), s.size(), out.data());
  grid_.assign(out.begin(), out.end());
  cache_.replace_points(slot, grid_.data(), T_world_ref);
  engines_.erase(std::remove_if(engines_.begin(), engines_.end(),
                                [slot](const BaseEngine& e) { return e.slot == slot; }),
                 engines_.end());
  thin_.erase(std::remove_if(thin_.begin(), thin_.end(),
                             [slot](const PendingThin& t) { return t.slot == slot; }),
              thin_.end());
}

// No state changes: the frame is not cached, not a base, and its pose does not feed the motion.
FrameReport Odometry::skip_incomplete(const Frame& f, const Eigen::Isometry3d* T_guess) const {
  FrameReport rep;
  rep.frame_index = f.index;
  rep.stamp_ns = f.stamp_ns;
  rep.ok = false;
  rep.flag = "incomplete revolution: skipped (include_incomplete registers it)";
  rep.T_world_sensor = T_guess != nullptr ? *T_guess : predict(f.stamp_ns);
  return rep;
}

// The cache must hold the bases and the frame being matched; with fewer slots it would never
// evict and flag every frame "full" (22 of 25 on a budget of 3 slots): an error at the start.
void Odometry::check_budget(const Frame& f) const {
  const size_t slot = cache::FrameCache::slot_bytes(f.rings, f.columns);
  const size_t need = static_cast<size_t>(cfg_.cache.max_bases) + 1;
  if (cfg_.cache.budget_bytes / slot < need)
    throw Error("odometry: the frame cache budget of " + std::to_string(cfg_.cache.budget_bytes) +
                " bytes holds " + std::to_string(cfg_.cache.budget_bytes / slot) +
                " slots of this " + std::to_string(f.rings) + " x " + std::to_string(f.columns) +
                " grid (" + std::to_string(slot) + " bytes each); max_bases + 1 = " +
                std::to_string(need) + " are needed (the bases and the frame being matched)");
}

FrameReport Odometry::register_frame(const Frame& f, const Eigen::Isometry3d* T_guess) {
  if (T_guess != nullptr)
    if (const char* why = icp::rigid_violation(T_guess->matrix()))
      throw Error(std::string("odometry: the pose guess ") + why);
  if (!f.complete && !cfg_.include_incomplete) return skip_incomplete(f, T_guess);
  FrameReport rep;
  rep.frame_index = f.index;
  rep.stamp_ns = f.stamp_ns;
  const bool shaped = f.rings > 0 && f.columns > 0 && f.first.valid.size() == f.cells() &&
                      f.first.xyz_m.size() == 3 * f.cells() && f.first.stamp_ns.size() == f.cells();
  // The reference time of this frame's pose. Deskewing to the start of the sweep (as before)
  // let an error e of the velocity shift the whole cloud by about e / 2, which the next
  // velocity took up with the opposite sign: an oscillation that grew (measured: 15 cm per
  // frame after 20 frames of a straight 5 m/s drive). About the middle, the same error only
  // stretches the cloud.
  int64_t ref_ns = cfg_.deskew && shaped ? sweep_middle(f) : f.stamp_ns;
  if (!stamps_.empty() && ref_ns <= stamps_.back()) ref_ns = f.stamp_ns;  // stamps out of order
  const double interval_ns = stamps_.empty() ? 0.0 : double(ref_ns - stamps_.back());
  const Eigen::Isometry3d T_pred = T_guess == nullptr ? predict(ref_ns)
                                   : poses_.empty()   ? *T_guess
                                                      : at_reference(*T_guess, f.stamp_ns, ref_ns);
  // T_pred carries a known motion on, or is a guess from elsewhere
  const bool predicted = poses_.size() >= 2 || (T_guess != nullptr && !poses_.empty());
  // the pose at the stamp, from the pose at the reference time and the motion since the last
  // frame's reference pose
  const auto at_stamp = [&](const Eigen::Isometry3d& T_ref) {
    // (the second frame's poses are its stamp's, as the first frame's: see below)
    if (poses_.size() < 2 || !(interval_ns > 0) || ref_ns == f.stamp_ns) return T_ref;
    return Eigen::Isometry3d(T_ref *
                             icp::se3_interpolate(poses_.back().inverse() * T_ref,
                                                  double(f.stamp_ns - ref_ns) / interval_ns));
  };
  const auto push = [&](const Eigen::Isometry3d& T_ref, const Eigen::Isometry3d& T_stamp) {
    poses_.push_back(T_ref);
    stamps_.push_back(ref_ns);
    reported_.push_back(T_stamp);
  };
  const auto flag = [&](const std::string& why) {
    rep.ok = false;
    rep.flag = why;
    rep.T_world_sensor = at_stamp(T_pred);
    push(T_pred, rep.T_world_sensor);
    return rep;
  };
  if (!shaped) return flag("frame grid arrays are inconsistent");
  if (f.valid_points() == 0) return flag("frame has no valid cell");
  if (!have_base_) check_budget(f);
  if (have_base_ && (f.rings != cache_.rings() || f.columns != cache_.columns()))
    return flag("frame grid differs from the base frames'");

  // deskew (optional) over the whole grid, so the cache keeps the corrected frame as a base
  auto t0 = Clock::now();
  const size_t cells = f.cells();
  const bool deskew = cfg_.deskew && interval_ns > 0;
  if (deskew) {
    s_.resize(cells);
    for (size_t c = 0; c < cells; ++c) {
      const int64_t st = f.first.stamp_ns[c];
      s_[c] = st ? double(st - ref_ns) / interval_ns : 0.0;
    }
    // one interval's motion; none for the second frame, whose points and the first frame's are
    // deskewed once their motion is measured (below), a guess only starting its match
    const Eigen::Isometry3d delta =
        poses_.size() >= 2 ? poses_.back().inverse() * T_pred : Eigen::Isometry3d::Identity();
    deskewed_.resize(3 * cells);
    icp::deskew(delta, s_.data(), f.first.xyz_m.data(), cells, deskewed_.data());
    grid_.assign(deskewed_.begin(), deskewed_.end());
  }
  const float* xyz = deskew ? grid_.data() : f.first.xyz_m.data();
  rep.deskew_ms += ms_since(t0);

  t0 = Clock::now();
  const int slot = cache_.write(f, xyz);
  rep.cache_ms += ms_since(t0);
  if (slot < 0) return flag("frame cache is full");

  // query points: valid cells inside the range gate, sensor frame, in scan order
  t0 = Clock::now();
  pts_.resize(3 * cells);
  size_t n = 0;
  const double min_r2 = cfg_.min_range_m > 0 ? cfg_.min_range_m * cfg_.min_range_m : -1.0;
  const double max_r2 = cfg_.max_range_m >= 0 ? cfg_.max_range_m * cfg_.max_range_m : -1.0;
  for (size_t c = 0; c < cells; ++c) {
    if (!f.first.valid[c]) continue;
    const float* p = xyz + 3 * c;
    if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2])) continue;
    const double x = p[0], y = p[1], z = p[2], r2 = x * x + y * y + z * z;
    if (r2 < min_r2 || r2 > max_r2) continue;  // the range gate, squared
    pts_[3 * n] = x;
    pts_[3 * n + 1] = y;
    pts_[3 * n + 2] = z;
    ++n;
  }
  query_ = voxel_subsample(pts_.data(), n, cfg_.voxel_m);
  rep.subsample_ms += ms_since(t0);
  rep.queries = query_.size() / 3;

  if (!have_base_) {  // the first frame defines the world (its pose at its stamp)
    first_slot_ = slot;
    first_ref_offset_ns_ = ref_ns - f.stamp_ns;
    rep.T_world_sensor = T_pred;
    cache_.set_pose(slot, T_pred);
    mark_base(slot);
    have_base_ = true;
    T_newest_base_ = T_pred;
    rep.base = true;
    push(T_pred, T_pred);  // until a motion is known, its reference pose is its stamp's
    return rep;
  }
  if (cache_.base_generation() != engine_generation_) {
    engine_generation_ = cache_.base_generation();
    sync_bases(rep);
  }
  // Coarse to fine: the first stage's cut-off covers 3 sigma of the recent prediction errors
  // (large until the velocity is known), each next stage halves it down to max_correspondence_m.
  std::vector<double> stages;
  for (double th = 3.0 * motion_sigma_m_; th > cfg_.icp.max_correspondence_m; th *= 0.5)
    stages.push_back(th);
  stages.push_back(cfg_.icp.max_correspondence_m);
  icp::IcpResult r;
  Eigen::Isometry3d T = T_pred;
  // the coarse stages' points: every coarse_stride-th query (the queries are in scan order,
  // one per voxel, so these still cover the whole scan); all of them where that would leave
  // few (a sparse scene: a coarse stage must not fail for want of correspondences)
  const size_t stride = static_cast<size_t>(cfg_.coarse_stride);
  const size_t min_coarse =
      std::max<size_t>(64, 2 * static_cast<size_t>(std::max(0, cfg_.icp.min_correspondences)));
  coarse_query_.clear();
  if (stages.size() > 1 && stride > 1 && rep.queries / stride >= min_coarse)
    for (size_t i = 0; i < rep.queries; i += stride)
      coarse_query_.insert(coarse_query_.end(), query_.begin() + 3 * i, query_.begin() + 3 * i + 3);
  // across the stages of one subset: same points, same engine; kept from frame to frame for
  // their memory only
  search_state_.reset();
  coarse_state_.reset();
  const icp::SearchFn search = [this](const double* q, size_t m, const nn::QueryOptions& qo,
                                      nn::QueryResult& res) {
    if (combined_)
      combined_->query(q, m, qo, res);
    else
      nn::query_merged(engine_ptrs_, q, m, qo, res, part_);
  };
  // one ICP run from T_start at cut-off th, into r, its counts and times into rep
  const auto match = [&](bool coarse, const Eigen::Isometry3d& T_start, double th,
                         int max_iterations) {
    icp::IcpOptions o = cfg_.icp;
    o.max_correspondence_m = th;
    o.kernel_scale_m = std::max(cfg_.icp.kernel_scale_m, th / 3.0);
    o.max_iterations = max_iterations;
    r = icp::register_points(search, targets_, coarse ? coarse_query_.data() : query_.data(),
                             coarse ? coarse_query_.size() / 3 : rep.queries, T_start, o,
                             coarse ? &coarse_state_ : &search_state_);
    rep.iterations += r.iterations;
    rep.computations += r.computations;
    rep.transform_ms += r.transform_ms;
    rep.search_ms += r.search_ms;
    rep.solve_ms += r.solve_ms;
  };
  // how far a pose is from the prediction, as the translation it causes at ref_range_m
  const auto deviation_m = [&](const Eigen::Isometry3d& T_est) {
    const Eigen::Isometry3d dev = T_pred.inverse() * T_est;
    return dev.translation().norm() + cfg_.ref_range_m * Eigen::AngleAxisd(dev.rotation()).angle();
  };
  // The first predicted frame (the third, or one with a guess): no prediction error is known
  // yet, so the stages start at initial_threshold_m although the prediction now carries a
  // measured motion (or another source's). The last stage
  // alone is tried from the prediction first, and kept if it converged within a third of its
  // cut-off of the prediction: the error that, from the next frame on, makes the schedule a
  // single stage anyway (3 sigma). Otherwise the stages run from the prediction as always.
  bool trial_kept = false;
  if (predicted && !have_prediction_error_ && stages.size() > 1 && cfg_.first_prediction_trial) {
    // a good prediction converges in 3-5 iterations (measured on the simulated drives); a trial
    // still moving after 8 has gone wrong (a sudden stop: 14 iterations before it was rejected)
    match(false, T_pred, cfg_.icp.max_correspondence_m, std::min(cfg_.icp.max_iterations, 8));
    trial_kept = r.failure.empty() && r.converged &&
                 3.0 * deviation_m(r.T_world_sensor) <= cfg_.icp.max_correspondence_m;
    if (!trial_kept) search_state_.reset();  // the stages start afresh
  }
  for (size_t si = 0; si < stages.size() && !trial_kept; ++si) {
    const double th = stages[si];
    const bool coarse = si + 1 < stages.size() && !coarse_query_.empty();
    match(coarse, T, th, cfg_.icp.max_iterations);
    // a subset can fail where every point would not (too few correspondences where the scan
    // overlaps the bases little: measured on a 20 m/s drive leaving the scene): that stage again
    // with every point, and the coarse stages after it too
    if (coarse && !r.failure.empty()) {
      coarse_query_.clear();
      match(false, T, th, cfg_.icp.max_iterations);
    }
    if (!r.failure.empty()) break;
    T = r.T_world_sensor;
  }
  rep.converged = r.converged;
  rep.correspondences = r.correspondences;
  rep.rmse_m = r.rmse_m;
  rep.nn_dist_m = r.nn_dist_m;
  if (r.failure.empty() && predicted) {
    // The prediction's error, as the translation it causes at ref_range_m. Only predictions
    // count: without a guess the second frame's is the first pose (no motion known yet), and its
    // "error" is the whole first motion (at 20 m/s and 60 deg/s: 4 m, which put the next
    // frame's first cut-off at 9 m and kept it above 1 m for six frames more). The average
    // starts from the first such error; initial_threshold_m stands in until then.
    const double dev_m = deviation_m(r.T_world_sensor);
    motion_sigma_m_ = have_prediction_error_
                          ? std::sqrt(0.5 * motion_sigma_m_ * motion_sigma_m_ + 0.5 * dev_m * dev_m)
                          : dev_m;
    have_prediction_error_ = true;
  }
  if (!r.failure.empty()) {
    cache_.clear(slot);
    return flag(r.failure);
  }
  Eigen::Isometry3d T_ref = r.T_world_sensor;
  if (deskew && poses_.size() == 1) {
    // The first interval: both frames were matched as measured (no velocity was known, so both
    // are skewed alike), which gives the motion between them at any equal phase of their sweeps:
    // r is the second frame's pose at its stamp. Now the reference poses (the first frame's
    // stamp pose moved to the middle of its sweep, the second by the same motion), and both
    // frames deskewed to them, so every base is corrected.
    const Eigen::Isometry3d delta = reported_[0].inverse() * r.T_world_sensor;
    const Eigen::Isometry3d T_ref0 =
        reported_[0] * icp::se3_interpolate(delta, double(first_ref_offset_ns_) / interval_ns);
    poses_[0] = T_ref0;
    T_ref = T_ref0 * delta;
    t0 = Clock::now();
    deskew_slot(first_slot_, delta, interval_ns, first_ref_offset_ns_, &T_ref0);
    deskew_slot(slot, delta, interval_ns, ref_ns - f.stamp_ns);
    rep.deskew_ms += ms_since(t0);
    T_newest_base_ = T_ref0;
    rep.T_world_sensor = r.T_world_sensor;
  } else {
    rep.T_world_sensor = at_stamp(T_ref);
  }
  push(T_ref, rep.T_world_sensor);

  // base decision: far enough from the newest base, and a match that used enough of the frame
  const Eigen::Isometry3d since = T_newest_base_.inverse() * T_ref;
  const bool moved = since.translation().norm() >= cfg_.base_min_translation_m ||
                     rotation_deg(since) >= cfg_.base_min_rotation_deg;
  const bool good =
      rep.queries > 0 && double(r.correspondences) >= cfg_.base_min_inlier_fraction * rep.queries;
  t0 = Clock::now();
  if (moved && good) {
    cache_.set_pose(slot, T_ref);
    mark_base(slot);
    T_newest_base_ = T_ref;
    rep.base = true;
  } else {
    cache_.clear(slot);
  }
  rep.cache_ms += ms_since(t0);
  return rep;
}

}  // namespace lidarnn::odometry
