// The coarse-to-fine cut-offs of the ICP stages: the first covers 3 sigma of the recent
// prediction errors (initial_threshold_m until one is measured), each next stage halves it down
// to the last, at max_correspondence_m. The first frame matched from a prediction before any
// error is known tries the last stage alone first (the first-prediction trial).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <vector>

#include "lidarnn/icp/icp.hpp"

namespace lidarnn::odometry {

class CutoffSchedule {
 public:
  struct Options {
    double initial_threshold_m = 4.0;
    double max_correspondence_m = 1.0;  ///< the last stage's cut-off
    double ref_range_m = 20.0;  ///< a rotation error counts as the shift it causes this far out
    bool first_prediction_trial = true;
  };
  explicit CutoffSchedule(const Options& o)
      : opt_(o), motion_sigma_m_(o.initial_threshold_m / 3.0) {}

  /// The stages' cut-offs, coarse to fine; the last is max_correspondence_m.
  std::vector<double> stages() const;
  /// Whether the last stage alone is tried from the prediction first: a predicted frame (a
  /// known motion, or a guess) before any prediction error is known, when there are coarse
  /// stages to save.
  bool trial(bool predicted, size_t stages) const;
  /// Whether a trial's result is kept: converged within a third of its cut-off of the
  /// prediction, the error that makes the next frame's schedule a single stage anyway (3 sigma).
  bool keep_trial(const icp::IcpResult& r, const Eigen::Isometry3d& T_pred) const;
  /// A predicted frame's registered pose: its prediction error joins the average.
  void record(const Eigen::Isometry3d& T_pred, const Eigen::Isometry3d& T_est);
  /// How far a pose is from the prediction, as the translation it causes at ref_range_m.
  double deviation_m(const Eigen::Isometry3d& T_pred, const Eigen::Isometry3d& T_est) const;

 private:
  Options opt_;
  double motion_sigma_m_;               // RMS of recent prediction errors (exponential average)
  bool have_prediction_error_ = false;  // an extrapolation was measured (motion_sigma_m_ is real)
};

}  // namespace lidarnn::odometry
