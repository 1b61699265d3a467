// The odometry's motion model: constant velocity between the poses at the frames' reference
// times (the middle of each sweep when deskewing, else the frame stamp). It predicts the next
// pose, moves a pose between a frame's stamp and its reference time on the per-frame twist, and
// keeps the trajectory (reference poses for prediction and deskew, stamp poses for the user).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "lidarnn/frame/frame.hpp"

namespace lidarnn::odometry {

/// When a frame is, for the motion model.
struct FrameTime {
  int64_t stamp_ns = 0;    ///< the frame's stamp: the time of the pose reported
  int64_t ref_ns = 0;      ///< the time of its reference pose
  double interval_ns = 0;  ///< since the last frame's reference time (0 for the first frame)
};

class MotionModel {
 public:
  explicit MotionModel(const Eigen::Isometry3d& T_world_first) : T_world_first_(T_world_first) {}

  /// The frame's times: its reference time is the middle of its sweep (`middle`: deskewing, a
  /// consistent grid), else, or when the stamps run backwards, its stamp.
  FrameTime frame_time(const FrameView& f, bool middle) const;
  /// The pose at stamp_ns on the constant velocity of the last two reference poses.
  Eigen::Isometry3d predict(int64_t stamp_ns) const;
  /// The pose the match starts from, at the reference time: the prediction, or T_guess (a pose
  /// at the frame's stamp from another source, or null) moved to the reference time.
  Eigen::Isometry3d prediction(const FrameTime& t, const Eigen::Isometry3d* T_guess) const;
  /// Whether that start carries a known motion on (two poses), or is a guess from elsewhere.
  bool predicts(bool guessed) const { return poses_.size() >= 2 || (guessed && !poses_.empty()); }
  /// The pose at the frame's stamp, from its pose at the reference time and the motion since
  /// the last reference pose.
  Eigen::Isometry3d at_stamp(const Eigen::Isometry3d& T_ref, const FrameTime& t) const;
  /// One interval's motion ending at T_ref, in the sensor frame at its start (the deskew
  /// motion); none until a motion is known.
  Eigen::Isometry3d interval_motion(const Eigen::Isometry3d& T_ref) const;

  /// Appends a frame's reference pose and its pose at the stamp.
  void push(const Eigen::Isometry3d& T_ref, const FrameTime& t, const Eigen::Isometry3d& T_stamp);
  /// The first frame defines the world: until a motion is known its reference pose is its
  /// stamp's.
  void push_first(const Eigen::Isometry3d& T, const FrameTime& t);
  /// The first interval, measured between two frames skewed alike (T_second_stamp: the second
  /// frame's pose at its stamp): the first frame's reference pose becomes its stamp pose moved
  /// to the middle of its sweep. Returns that pose; `delta` is the motion between the frames.
  Eigen::Isometry3d settle_first(const Eigen::Isometry3d& T_second_stamp, double interval_ns,
                                 Eigen::Isometry3d& delta);

  size_t frames() const { return poses_.size(); }
  /// the first frame's reference time - its stamp
  int64_t first_ref_offset_ns() const { return first_ref_offset_ns_; }
  /// every registered frame's pose at its stamp
  const std::vector<Eigen::Isometry3d>& reported() const { return reported_; }

 private:
  // a pose at the frame's stamp moved to its reference time, on the constant twist from the
  // last reference pose
  Eigen::Isometry3d at_reference(const Eigen::Isometry3d& T_stamp, int64_t stamp_ns,
                                 int64_t ref_ns) const;

  Eigen::Isometry3d T_world_first_;
  // the poses at each frame's reference time and those times: what prediction, deskew and the
  // bases use
  std::vector<Eigen::Isometry3d> poses_;
  std::vector<int64_t> stamps_;
  std::vector<Eigen::Isometry3d> reported_;  // at the frames' stamps
  int64_t first_ref_offset_ns_ = 0;
};

}  // namespace lidarnn::odometry
