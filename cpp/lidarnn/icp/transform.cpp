#include "lidarnn/icp/transform.hpp"

#include <cmath>

#include "lidarnn/error.hpp"

namespace lidarnn::icp {

namespace {
template <class T>
void transform_impl(const Eigen::Isometry3d& Tw, const T* p, size_t n, double* out) {
  for (size_t i = 0; i < n; ++i) {
    // Eigen's own product, as BaseSet and PaperSearch::frame_to_world compute world points, so
    // a frame transformed here gives the engines bit-identical queries
    const Eigen::Vector3d w = Tw * Eigen::Vector3d(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
    out[3 * i] = w.x();
    out[3 * i + 1] = w.y();
    out[3 * i + 2] = w.z();
  }
}
}  // namespace

void transform_points(const Eigen::Isometry3d& T, const float* p, size_t n, double* out) {
  transform_impl(T, p, n, out);
}
void transform_points(const Eigen::Isometry3d& T, const double* p, size_t n, double* out) {
  transform_impl(T, p, n, out);
}

fixed::PoseQ quantize_pose(const Eigen::Isometry3d& T) {
  if (!T.matrix().allFinite()) throw Error("pose transform: the pose is not finite");
  fixed::PoseQ q{};
  const double rs = std::ldexp(1.0, fixed::kRotFrac), ts = std::ldexp(1.0, fixed::kTransFrac);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) q.r[3 * r + c] = static_cast<int32_t>(std::lround(T(r, c) * rs));
    const double t_q = std::round(T(r, 3) * 1000.0 * ts);  // m -> 1/16 mm
    if (std::abs(t_q) > 2147483647.0)
      throw Error("pose transform: translation beyond the fixed-point range (about 134 km)");
    q.t[r] = static_cast<int32_t>(t_q);
  }
  return q;
}

void transform_points_fixed(const fixed::PoseQ& T, const fixed::Xyz32* p, size_t n,
                            fixed::Xyz32* out) {
  for (size_t i = 0; i < n; ++i) out[i] = fixed::transform(T, p[i]);
}

Eigen::Isometry3d se3_exp(const Eigen::Matrix<double, 6, 1>& xi) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d w = xi.head<3>();
  const double angle = w.norm();
  if (angle > 0) T.linear() = Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
  T.translation() = xi.tail<3>();
  return T;
}

Eigen::Matrix<double, 6, 1> se3_log(const Eigen::Isometry3d& T) {
  Eigen::Matrix<double, 6, 1> xi;
  const Eigen::AngleAxisd aa(T.rotation());
  xi.head<3>() = aa.axis() * aa.angle();
  xi.tail<3>() = T.translation();
  return xi;
}

Eigen::Isometry3d predict_constant_velocity(const Eigen::Isometry3d& T_prev2,
                                            const Eigen::Isometry3d& T_prev1, double dt_prev_s,
                                            double dt_next_s) {
  const Eigen::Isometry3d delta = T_prev2.inverse() * T_prev1;  // in the sensor frame
  if (!(dt_prev_s > 0 && dt_next_s > 0) || dt_prev_s == dt_next_s) return T_prev1 * delta;
  Eigen::Matrix<double, 6, 1> xi = se3_log(delta);
  xi *= dt_next_s / dt_prev_s;
  return T_prev1 * se3_exp(xi);
}

void deskew(const Eigen::Isometry3d& delta, const double* s, const float* p, size_t n,
            double* out) {
  const Eigen::AngleAxisd aa(delta.rotation());
  const Eigen::Vector3d t = delta.translation();
  const double theta = aa.angle();
  const double kx = aa.axis().x(), ky = aa.axis().y(), kz = aa.axis().z();
  // Rodrigues, R(phi) v = v cos(phi) + (k x v) sin(phi) + k (k . v)(1 - cos(phi)), per point at
  // phi = s theta. Within a sweep |phi| is small (0.25 rad is 143 deg/s at 10 Hz), and there
  // sin and 1 - cos are their Taylor series to x^13 and x^14 (remainder below 1e-20): a libm
  // sincos and a rotation matrix per point were most of this stage.
  const bool series = std::abs(theta) <= 0.25;
  for (size_t i = 0; i < n; ++i) {
    const double x = p[3 * i], y = p[3 * i + 1], z = p[3 * i + 2], si = s[i];
    if (!(std::isfinite(si) && std::isfinite(x) && std::isfinite(y) && std::isfinite(z))) {
      out[3 * i] = x;
      out[3 * i + 1] = y;
      out[3 * i + 2] = z;
      continue;
    }
    const double phi = theta * si;
    double sn, omc;  // sin(phi), 1 - cos(phi)
    if (series && std::abs(phi) <= 0.25) {
      const double x2 = phi * phi;
      sn = phi * (1 - x2 / 6 * (1 - x2 / 20 * (1 - x2 / 42 * (1 - x2 / 72 * (1 - x2 / 110 * (1 - x2 / 156))))));
      omc = x2 / 2 * (1 - x2 / 12 * (1 - x2 / 30 * (1 - x2 / 56 * (1 - x2 / 90 * (1 - x2 / 132 * (1 - x2 / 182))))));
    } else {
      sn = std::sin(phi);
      omc = 2 * std::sin(0.5 * phi) * std::sin(0.5 * phi);
    }
    const double c = 1 - omc;
    const double kv = kx * x + ky * y + kz * z;
    const double cx = ky * z - kz * y, cy = kz * x - kx * z, cz = kx * y - ky * x;
    out[3 * i] = x * c + cx * sn + kx * kv * omc + si * t.x();
    out[3 * i + 1] = y * c + cy * sn + ky * kv * omc + si * t.y();
    out[3 * i + 2] = z * c + cz * sn + kz * kv * omc + si * t.z();
  }
}

}  // namespace lidarnn::icp
