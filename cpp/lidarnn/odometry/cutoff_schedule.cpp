#include "lidarnn/odometry/cutoff_schedule.hpp"

#include <cmath>

namespace lidarnn::odometry {

std::vector<double> CutoffSchedule::stages() const {
  std::vector<double> stages;
  for (double th = 3.0 * motion_sigma_m_; th > opt_.max_correspondence_m; th *= 0.5)
    stages.push_back(th);
  stages.push_back(opt_.max_correspondence_m);
  return stages;
}

bool CutoffSchedule::trial(bool predicted, size_t stages) const {
  // No prediction error is known yet, so the stages would start at initial_threshold_m although
  // the prediction now carries a measured motion (or another source's).
  return predicted && !have_prediction_error_ && stages > 1 && opt_.first_prediction_trial;
}

bool CutoffSchedule::keep_trial(const icp::IcpResult& r, const Eigen::Isometry3d& T_pred) const {
  return r.failure.empty() && r.converged &&
         3.0 * deviation_m(T_pred, r.T_world_sensor) <= opt_.max_correspondence_m;
}

double CutoffSchedule::deviation_m(const Eigen::Isometry3d& T_pred,
                                   const Eigen::Isometry3d& T_est) const {
  const Eigen::Isometry3d dev = T_pred.inverse() * T_est;
  return dev.translation().norm() + opt_.ref_range_m * Eigen::AngleAxisd(dev.rotation()).angle();
}

void CutoffSchedule::record(const Eigen::Isometry3d& T_pred, const Eigen::Isometry3d& T_est) {
  // Only predictions count: without a guess the second frame's start is the first pose (no
  // motion known yet), and its "error" is the whole first motion (at 20 m/s and 60 deg/s: 4 m,
  // which put the next frame's first cut-off at 9 m and kept it above 1 m for six frames more).
  // The average starts from the first such error; initial_threshold_m stands in until then.
  const double dev_m = deviation_m(T_pred, T_est);
  motion_sigma_m_ = have_prediction_error_
                        ? std::sqrt(0.5 * motion_sigma_m_ * motion_sigma_m_ + 0.5 * dev_m * dev_m)
                        : dev_m;
  have_prediction_error_ = true;
}

}  // namespace lidarnn::odometry
