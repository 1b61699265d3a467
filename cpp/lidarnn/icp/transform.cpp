#include "lidarnn/icp/transform.hpp"

#include <algorithm>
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

namespace {
// The twist of delta: unit axis k, angle theta, and v with translation(s) = V(s theta k) s v;
// V(w) = I + (1 - cos th) / th^2 [w]x + (th - sin th) / th^3 [w]x^2 (the SE(3) exponential's).
struct Twist {
  Eigen::Vector3d k, v, kv, kkv;  // kv = k x v, kkv = k x (k x v)
  double theta;
};
Twist twist_of(const Eigen::Isometry3d& delta) {
  const Eigen::AngleAxisd aa(delta.rotation());
  Twist w;
  w.k = aa.axis();
  w.theta = aa.angle();
  Eigen::Matrix3d K;
  K << 0, -w.k.z(), w.k.y(), w.k.z(), 0, -w.k.x(), -w.k.y(), w.k.x(), 0;
  const double th = w.theta;
  const Eigen::Matrix3d V =
      th < 1e-12 ? Eigen::Matrix3d::Identity()
                 : Eigen::Matrix3d(Eigen::Matrix3d::Identity() +
                                   2 * std::sin(0.5 * th) * std::sin(0.5 * th) / th * K +
                                   (th - std::sin(th)) / th * K * K);
  w.v = V.partialPivLu().solve(delta.translation());
  w.kv = w.k.cross(w.v);
  w.kkv = w.k.cross(w.kv);
  return w;
}
}  // namespace

const char* rigid_violation(const Eigen::Matrix4d& M) {
  if (!M.allFinite() || M.row(3) != Eigen::RowVector4d(0, 0, 0, 1))
    return "must be a finite 4 x 4 rigid transform with last row 0 0 0 1";
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-6 ||
      R.determinant() < 0)
    return "rotation is not orthonormal (R^T R != I or det R < 0)";
  return nullptr;
}

Eigen::Isometry3d se3_interpolate(const Eigen::Isometry3d& delta, double s) {
  const Twist w = twist_of(delta);
  const double phi = s * w.theta;
  const double inv_th =
      w.theta > 1e-12 ? 1 / w.theta : 0;  // (the terms it scales vanish with theta)
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(phi, w.k).toRotationMatrix();
  const double omc = 2 * std::sin(0.5 * phi) * std::sin(0.5 * phi);
  T.translation() = s * w.v + omc * inv_th * w.kv + (phi - std::sin(phi)) * inv_th * w.kkv;
  return T;
}

void deskew(const Eigen::Isometry3d& delta, const double* s, const float* p, size_t n,
            double* out) {
  const Twist w = twist_of(delta);
  const double theta = w.theta;
  const double kx = w.k.x(), ky = w.k.y(), kz = w.k.z();
  const double vx = w.v.x(), vy = w.v.y(), vz = w.v.z();
  const double inv_th = theta > 1e-12 ? 1 / theta : 0;
  // translation(s) = s v + (1 - cos phi) / theta (k x v) + (phi - sin phi) / theta (k x (k x v))
  const double ax = w.kv.x() * inv_th, ay = w.kv.y() * inv_th, az = w.kv.z() * inv_th;
  const double bx = w.kkv.x() * inv_th, by = w.kkv.y() * inv_th, bz = w.kkv.z() * inv_th;
  // Rodrigues, R(phi) v = v cos(phi) + (k x v) sin(phi) + k (k . v)(1 - cos(phi)), per point at
  // phi = s theta. Within a sweep |phi| is small (0.25 rad is 143 deg/s at 10 Hz), and there
  // sin and 1 - cos are their Taylor series to x^13 and x^14 (remainder below 1e-20): a libm
  // sincos and a rotation matrix per point were most of this stage.
  // Two passes: the series for every point (in chunks of contiguous x, y, z, branch-free, so
  // it vectorises), then libm for the few beyond the series' range; non-finite points or stamps
  // are left as they are.
  constexpr size_t kChunk = 256;
  double px[kChunk], py[kChunk], pz[kChunk], ox[kChunk], oy[kChunk], oz[kChunk], arc_a[kChunk],
      arc_b[kChunk];
  for (size_t i0 = 0; i0 < n; i0 += kChunk) {
    const size_t m = std::min(kChunk, n - i0);
    for (size_t j = 0; j < m; ++j) {
      px[j] = p[3 * (i0 + j)];
      py[j] = p[3 * (i0 + j) + 1];
      pz[j] = p[3 * (i0 + j) + 2];
    }
    for (size_t j = 0; j < m; ++j) {
      const double x = px[j], y = py[j], z = pz[j], si = s[i0 + j];
      const double phi = theta * si, x2 = phi * phi;
      // (products by constant reciprocals: a division per term did not vectorise well)
      constexpr double r6 = 1.0 / 6, r20 = 1.0 / 20, r42 = 1.0 / 42, r72 = 1.0 / 72,
                       r110 = 1.0 / 110, r156 = 1.0 / 156;
      constexpr double r12 = 1.0 / 12, r30 = 1.0 / 30, r56 = 1.0 / 56, r90 = 1.0 / 90,
                       r132 = 1.0 / 132, r182 = 1.0 / 182;
      const double sn =
          phi *
          (1 - x2 * r6 *
                   (1 - x2 * r20 *
                            (1 - x2 * r42 * (1 - x2 * r72 * (1 - x2 * r110 * (1 - x2 * r156))))));
      const double omc =
          x2 * 0.5 *
          (1 - x2 * r12 *
                   (1 - x2 * r30 *
                            (1 - x2 * r56 * (1 - x2 * r90 * (1 - x2 * r132 * (1 - x2 * r182))))));
      const double c = 1 - omc, kv = kx * x + ky * y + kz * z;
      const double ux = ky * z - kz * y, uy = kz * x - kx * z, uz = kx * y - ky * x;
      // every point moved, and the non-finite ones put back below: a choice between two
      // formulas here kept the compiler from vectorizing this loop
      ox[j] = x * c + ux * sn + kx * kv * omc + si * vx;
      oy[j] = y * c + uy * sn + ky * kv * omc + si * vy;
      oz[j] = z * c + uz * sn + kz * kv * omc + si * vz;
      // (phi^3 / 6 and up, as a difference: its absolute error stays near 1e-17, far below
      // what it scales)
      arc_a[j] = omc;
      arc_b[j] = phi - sn;
    }
    // the arc's part of the translation, in a loop of its own (in the one above, GCC 12 no
    // longer vectorised it: measured 3.5x slower)
    for (size_t j = 0; j < m; ++j) {
      ox[j] += arc_a[j] * ax + arc_b[j] * bx;
      oy[j] += arc_a[j] * ay + arc_b[j] * by;
      oz[j] += arc_a[j] * az + arc_b[j] * bz;
    }
    // a non-finite point or stamp: the point as it is
    for (size_t j = 0; j < m; ++j) {
      const bool ok = std::isfinite(s[i0 + j]) && std::isfinite(px[j]) && std::isfinite(py[j]) &&
                      std::isfinite(pz[j]);
      out[3 * (i0 + j)] = ok ? ox[j] : px[j];
      out[3 * (i0 + j) + 1] = ok ? oy[j] : py[j];
      out[3 * (i0 + j) + 2] = ok ? oz[j] : pz[j];
    }
  }
  for (size_t i = 0; i < n; ++i) {
    const double x = p[3 * i], y = p[3 * i + 1], z = p[3 * i + 2], si = s[i];
    const double phi = theta * si;
    if (!(std::abs(phi) > 0.25) || !std::isfinite(phi) || !std::isfinite(x) || !std::isfinite(y) ||
        !std::isfinite(z))
      continue;
    const double sn = std::sin(phi), omc = 2 * std::sin(0.5 * phi) * std::sin(0.5 * phi);
    const double c = 1 - omc, kv = kx * x + ky * y + kz * z;
    const double cx = ky * z - kz * y, cy = kz * x - kx * z, cz = kx * y - ky * x;
    const double pms = phi - sn;
    out[3 * i] = x * c + cx * sn + kx * kv * omc + (si * vx + omc * ax + pms * bx);
    out[3 * i + 1] = y * c + cy * sn + ky * kv * omc + (si * vy + omc * ay + pms * by);
    out[3 * i + 2] = z * c + cz * sn + kz * kv * omc + (si * vz + omc * az + pms * bz);
  }
}

}  // namespace lidarnn::icp
