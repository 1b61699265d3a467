// The pose transform stage (paper §II-B, eq. 3): p_world = R p_sensor + t for a whole frame, in
// float64 (what the float engines search with) and in the fixed-point path of A1 (what the RTL
// computes), plus the motion helpers scan matching needs (constant-velocity prediction, deskew).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "lidarnn/fixed/formats.hpp"

namespace lidarnn::icp {

/// out[3i+k] = (T * p_i)[k] in float64; p: n x 3 sensor-frame points (float or double). NaN
/// points stay NaN.
void transform_points(const Eigen::Isometry3d& T, const float* p, size_t n, double* out);
void transform_points(const Eigen::Isometry3d& T, const double* p, size_t n, double* out);

/// T in the fixed-point format of fixed::PoseQ (R in 2^-23, t in 1/16 mm), rounded to nearest.
/// Throws lidarnn::Error if T is not finite or |t| exceeds the format (about 134 km).
fixed::PoseQ quantize_pose(const Eigen::Isometry3d& T);
/// The fixed-point path over a frame: out[i] = fixed::transform(T, p[i]) (mm, sensor -> world).
void transform_points_fixed(const fixed::PoseQ& T, const fixed::Xyz32* p, size_t n,
                            fixed::Xyz32* out);

/// Why a 4 x 4 matrix is not a rigid transform ("must be a finite 4 x 4 rigid transform with
/// last row 0 0 0 1", or "rotation is not orthonormal ..."), or nullptr if it is one (R^T R = I
/// within 1e-6, det R > 0). Every pose taken from a caller is checked with it.
const char* rigid_violation(const Eigen::Matrix4d& M);

/// SE(3) increments as 6-vectors (rotation vector omega in rad, translation v in m), applied on
/// the left: exp(xi) * T with exp(xi) = (AngleAxis(omega), v).
Eigen::Isometry3d se3_exp(const Eigen::Matrix<double, 6, 1>& xi);
Eigen::Matrix<double, 6, 1> se3_log(const Eigen::Isometry3d& T);

/// Constant velocity: the motion between the last two poses, repeated (scaled by the ratio of
/// the frame intervals when the stamps are given and positive).
Eigen::Isometry3d predict_constant_velocity(const Eigen::Isometry3d& T_prev2,
                                            const Eigen::Isometry3d& T_prev1, double dt_prev_s = 0,
                                            double dt_next_s = 0);

/// The sensor at time fraction s of a motion `delta` (one interval, in the sensor frame at
/// s = 0) under a constant twist: exp(s log delta) on SE(3) (s = 1: delta; any real s).
Eigen::Isometry3d se3_interpolate(const Eigen::Isometry3d& delta, double s);

/// Deskew: a point measured at time fraction s of a motion `delta` (the sensor's motion over
/// one interval, expressed in the sensor frame at s = 0) is moved to the s = 0 sensor frame:
/// p0 = se3_interpolate(delta, s) p (the constant twist's rotation and its arc, not the chord:
/// a linear translation was off by up to 8 cm at a sweep's end at 20 m/s and 60 deg/s).
/// s_i per point, any sign (NaN point or non-finite s: left as it is).
void deskew(const Eigen::Isometry3d& delta, const double* s, const float* p, size_t n, double* out);

}  // namespace lidarnn::icp
