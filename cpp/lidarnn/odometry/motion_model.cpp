#include "lidarnn/odometry/motion_model.hpp"

#include <algorithm>
#include <climits>

#include "lidarnn/icp/transform.hpp"

namespace lidarnn::odometry {

namespace {
// The middle of a frame's sweep: halfway between its earliest and latest point stamps (the
// frame stamp if no valid cell has one).
int64_t sweep_middle(const FrameView& f) {
  int64_t lo = INT64_MAX, hi = INT64_MIN;
  for (size_t c = 0; c < f.cells(); ++c) {
    const int64_t st = f.cell_stamp_ns[c];
    if (!f.valid[c] || st == 0) continue;
    lo = std::min(lo, st);
    hi = std::max(hi, st);
  }
  return lo > hi ? f.stamp_ns : lo + (hi - lo) / 2;
}
}  // namespace

FrameTime MotionModel::frame_time(const FrameView& f, bool middle) const {
  // About the middle of the sweep an error e of the velocity only stretches the cloud; about
  // its start it shifted the whole cloud by about e / 2, which the next velocity took up with
  // the opposite sign: an oscillation that grew (measured: 15 cm per frame after 20 frames of
  // a straight 5 m/s drive).
  FrameTime t;
  t.stamp_ns = f.stamp_ns;
  t.ref_ns = middle ? sweep_middle(f) : f.stamp_ns;
  if (!stamps_.empty() && t.ref_ns <= stamps_.back()) t.ref_ns = f.stamp_ns;  // out of order
  t.interval_ns = stamps_.empty() ? 0.0 : double(t.ref_ns - stamps_.back());
  return t;
}

Eigen::Isometry3d MotionModel::predict(int64_t stamp_ns) const {
  const size_t n = poses_.size();
  if (n == 0) return T_world_first_;
  if (n == 1) return poses_[0];
  const double dt_prev = double(stamps_[n - 1] - stamps_[n - 2]) * 1e-9;
  const double dt_next = double(stamp_ns - stamps_[n - 1]) * 1e-9;
  return icp::predict_constant_velocity(poses_[n - 2], poses_[n - 1], dt_prev, dt_next);
}

Eigen::Isometry3d MotionModel::prediction(const FrameTime& t,
                                          const Eigen::Isometry3d* T_guess) const {
  return T_guess == nullptr ? predict(t.ref_ns)
         : poses_.empty()   ? *T_guess
                            : at_reference(*T_guess, t.stamp_ns, t.ref_ns);
}

Eigen::Isometry3d MotionModel::at_reference(const Eigen::Isometry3d& T_stamp, int64_t stamp_ns,
                                            int64_t ref_ns) const {
  // until a motion is known the reference poses are the stamps' (settle_first)
  if (poses_.size() < 2 || ref_ns == stamp_ns || stamp_ns <= stamps_.back()) return T_stamp;
  const Eigen::Isometry3d& P = poses_.back();
  const double s = double(ref_ns - stamps_.back()) / double(stamp_ns - stamps_.back());
  return Eigen::Isometry3d(P * icp::se3_interpolate(P.inverse() * T_stamp, s));
}

Eigen::Isometry3d MotionModel::at_stamp(const Eigen::Isometry3d& T_ref, const FrameTime& t) const {
  // (the second frame's poses are its stamp's, as the first frame's: settle_first)
  if (poses_.size() < 2 || !(t.interval_ns > 0) || t.ref_ns == t.stamp_ns) return T_ref;
  return Eigen::Isometry3d(T_ref *
                           icp::se3_interpolate(poses_.back().inverse() * T_ref,
                                                double(t.stamp_ns - t.ref_ns) / t.interval_ns));
}

Eigen::Isometry3d MotionModel::interval_motion(const Eigen::Isometry3d& T_ref) const {
  // none for the second frame: its points and the first frame's are deskewed once their motion
  // is measured (settle_first), a guess only starting its match
  return poses_.size() >= 2 ? poses_.back().inverse() * T_ref : Eigen::Isometry3d::Identity();
}

void MotionModel::push(const Eigen::Isometry3d& T_ref, const FrameTime& t,
                       const Eigen::Isometry3d& T_stamp) {
  poses_.push_back(T_ref);
  stamps_.push_back(t.ref_ns);
  reported_.push_back(T_stamp);
}

void MotionModel::push_first(const Eigen::Isometry3d& T, const FrameTime& t) {
  first_ref_offset_ns_ = t.ref_ns - t.stamp_ns;
  push(T, t, T);
}

Eigen::Isometry3d MotionModel::settle_first(const Eigen::Isometry3d& T_second_stamp,
                                            double interval_ns, Eigen::Isometry3d& delta) {
  // Both frames were matched as measured (no velocity was known, so both are skewed alike),
  // which gives the motion between them at any equal phase of their sweeps.
  delta = reported_[0].inverse() * T_second_stamp;
  const Eigen::Isometry3d T_ref0 =
      reported_[0] * icp::se3_interpolate(delta, double(first_ref_offset_ns_) / interval_ns);
  poses_[0] = T_ref0;
  return T_ref0;
}

}  // namespace lidarnn::odometry
