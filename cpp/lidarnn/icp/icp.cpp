#include "lidarnn/icp/icp.hpp"

#include <chrono>
#include <cmath>

#include "lidarnn/error.hpp"
#include "lidarnn/icp/transform.hpp"

namespace lidarnn::icp {

namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

/// IRLS weight of a residual r for the kernel (w(0) = 1).
double weight(Kernel k, double sigma, double r) {
  switch (k) {
    case Kernel::kNone:
      return 1.0;
    case Kernel::kHuber:
      return std::abs(r) <= sigma ? 1.0 : sigma / std::abs(r);
    case Kernel::kCauchy:
      return 1.0 / (1.0 + (r * r) / (sigma * sigma));
    case Kernel::kGemanMcClure: {
      const double s2 = sigma * sigma, d = s2 + r * r;
      return (s2 * s2) / (d * d);
    }
  }
  return 1.0;
}

void check(const IcpOptions& o) {
  if (!(o.max_correspondence_m > 0) || !std::isfinite(o.max_correspondence_m))
    throw Error("icp: max_correspondence_m must be finite and > 0");
  if (!(o.kernel_scale_m > 0)) throw Error("icp: kernel_scale_m must be > 0");
  if (o.max_iterations < 1) throw Error("icp: max_iterations must be >= 1");
  if (o.threads < 1) throw Error("icp: threads must be >= 1");
}

/// The normal equations of one iteration, H xi = -g, over its correspondences. Point-to-plane
/// sums H's lower triangle and g in arrays (see add_plane); point-to-point into H and g.
struct NormalEquations {
  bool plane = false;
  Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
  double h_lower[21] = {}, g_sum[6] = {};
  size_t used = 0;
  double sq_sum = 0;
};

/// The search's options for these n queries: the cut-off, and the hints and query state that
/// one registration leaves for the next of the same points (state).
nn::QueryOptions search_options(const IcpOptions& opt, size_t n, SearchState& st) {
  nn::QueryOptions qo;
  qo.k = 1;
  qo.max_distance_m = opt.max_correspondence_m;
  qo.threads = opt.threads;
  // Each iteration starts each query's search at the last neighbour found (hints), and the exact
  // engine answers what it can from the points it kept last time (the query state): the queries
  // have moved only by the last small update. Neither changes an answer.
  if (st.hint_base.size() == n && st.hint_index.size() == n) {
    qo.hint_base = st.hint_base.data();
    qo.hint_index = st.hint_index.data();
  }
  qo.state = &st.query_state;
  // the first iteration starts at the prediction (odometry) or the caller's guess: its update is
  // usually within the margin already; the queries are subsampled, sparse (see nn::QueryState)
  st.query_state.first_margin_m = st.query_state.margin_m;
  st.query_state.follow_step = false;
  return qo;
}

/// The neighbours of the transformed points, kept as the next iteration's hints.
void search_step(const SearchFn& search, const double* q, size_t n, nn::QueryOptions& qo,
                 nn::QueryResult& nnr, SearchState& st) {
  search(q, n, qo, nnr);
  st.hint_base.assign(nnr.base.begin(), nnr.base.end());
  st.hint_index.assign(nnr.index.begin(), nnr.index.end());
  qo.hint_base = st.hint_base.data();
  qo.hint_index = st.hint_index.data();
}

/// The world normal of base b's cell (NaN where none is known).
Eigen::Vector3d target_normal(const TargetBase& b, int32_t cell) {
  if (b.normal_world != nullptr) {
    const double* nw = b.normal_world + 3 * size_t(cell);
    return Eigen::Vector3d(nw[0], nw[1], nw[2]);
  }
  const float* ns = b.normal_sensor + 3 * size_t(cell);
  return b.T_world_base.linear() * Eigen::Vector3d(ns[0], ns[1], ns[2]);
}

/// One point-to-plane pair: residual along the normal nv; false: no plane known there.
bool add_plane(const Eigen::Vector3d& p, const Eigen::Vector3d& d, const Eigen::Vector3d& nv,
               const IcpOptions& opt, NormalEquations& eq) {
  if (!nv.allFinite()) return false;
  const double r = nv.dot(d);
  const Eigen::Vector3d pn = p.cross(nv);
  const double J[6] = {pn.x(), pn.y(), pn.z(), nv.x(), nv.y(), nv.z()};
  const double w = weight(opt.kernel, opt.kernel_scale_m, r);
  double wJ[6];
  for (int a = 0; a < 6; ++a) wJ[a] = w * J[a];
  // H(a, b) += (w J_a) J_b for a >= b, what the LDLT reads: the same products as Eigen's outer
  // product (the same poses), 21 sums instead of its 36 (measured: 10-15 % less solve time)
  int e = 0;
  for (int a = 0; a < 6; ++a)
    for (int c = 0; c <= a; ++c) eq.h_lower[e++] += wJ[a] * J[c];
  for (int a = 0; a < 6; ++a) eq.g_sum[a] += wJ[a] * r;
  eq.sq_sum += r * r;
  return true;
}

/// One point-to-point pair: residual d.
void add_point(const Eigen::Vector3d& p, const Eigen::Vector3d& d, const IcpOptions& opt,
               NormalEquations& eq) {
  Eigen::Matrix<double, 3, 6> J;
  J.leftCols<3>() << 0, p.z(), -p.y(), -p.z(), 0, p.x(), p.y(), -p.x(), 0;
  J.rightCols<3>().setIdentity();
  const double w = weight(opt.kernel, opt.kernel_scale_m, d.norm());
  eq.H.noalias() += w * J.transpose() * J;
  eq.g.noalias() += w * J.transpose() * d;
  eq.sq_sum += d.squaredNorm();
}

/// The correspondences of one iteration (every query with a neighbour, and for point-to-plane a
/// normal there) in the normal equations; their distances and the search's computations into
/// res. Left increment: d(exp(xi) p)/d(xi) = [-[p]x | I].
NormalEquations correspondences(const std::vector<TargetBase>& targets, const double* q, size_t n,
                                const nn::QueryResult& nnr, const IcpOptions& opt, IcpResult& res) {
  NormalEquations eq;
  eq.plane = opt.metric == Metric::kPointToPlane;
  res.nn_dist_m.clear();
  for (size_t i = 0; i < n; ++i) {
    res.computations += nnr.computations[i];
    if (!nnr.found[i]) continue;
    const TargetBase& b = targets[nnr.base[i]];
    const int32_t cell = nnr.index[i];
    const float* bp = b.xyz_m + 3 * size_t(cell);
    const Eigen::Vector3d target = b.T_world_base * Eigen::Vector3d(bp[0], bp[1], bp[2]);
    const Eigen::Vector3d p(q[3 * i], q[3 * i + 1], q[3 * i + 2]);
    const Eigen::Vector3d d = p - target;
    if (eq.plane) {
      if (!add_plane(p, d, target_normal(b, cell), opt, eq)) continue;  // no plane known there
    } else {
      add_point(p, d, opt, eq);
    }
    res.nn_dist_m.push_back(std::sqrt(nnr.sq_dist_m2[i]));
    ++eq.used;
  }
  return eq;
}

/// The increment xi (rotation, translation) that solves the normal equations.
Eigen::Matrix<double, 6, 1> solve(const NormalEquations& eq) {
  Eigen::Matrix<double, 6, 6> H = eq.H;
  Eigen::Matrix<double, 6, 1> g = eq.g;
  if (eq.plane) {
    int e = 0;
    for (int a = 0; a < 6; ++a) {
      for (int c = 0; c <= a; ++c) H(a, c) = H(c, a) = eq.h_lower[e++];
      g(a) = eq.g_sum[a];
    }
  }
  return H.ldlt().solve(-g);
}

/// T moved by the increment xi (T_prev: the pose before T's increment); true: converged, when
/// the increment is below both thresholds or undid the one before.
bool update_pose(const Eigen::Matrix<double, 6, 1>& xi, const IcpOptions& opt, int it,
                 Eigen::Isometry3d& T, Eigen::Isometry3d& T_prev) {
  Eigen::Isometry3d T_next = se3_exp(xi) * T;
  // keep R orthonormal over many small updates
  T_next.linear() = Eigen::Quaterniond(T_next.rotation()).normalized().toRotationMatrix();
  // A two-step cycle: the increment undid the one before (a neighbour that switches between
  // two base points as the pose flips back and forth, each pose's correspondences pointing at
  // the other; measured on the simulated street at 5 m/s: 0.34 mm steps repeated until
  // max_iterations). The two poses are within the convergence thresholds of each other, as
  // close as ICP gets on these correspondences: converged.
  const Eigen::Isometry3d back = T_prev.inverse() * T_next;
  const bool cycle = it > 0 &&
                     Eigen::AngleAxisd(back.rotation()).angle() < opt.converged_rotation_rad &&
                     back.translation().norm() < opt.converged_translation_m;
  T_prev = T;
  T = T_next;
  return cycle || (xi.head<3>().norm() < opt.converged_rotation_rad &&
                   xi.tail<3>().norm() < opt.converged_translation_m);
}

}  // namespace

Metric parse_metric(const std::string& s) {
  if (s == "point_to_point") return Metric::kPointToPoint;
  if (s == "point_to_plane") return Metric::kPointToPlane;
  throw Error("unknown ICP metric '" + s + "'; known: point_to_point, point_to_plane");
}

Kernel parse_kernel(const std::string& s) {
  if (s == "none") return Kernel::kNone;
  if (s == "huber") return Kernel::kHuber;
  if (s == "cauchy") return Kernel::kCauchy;
  if (s == "geman_mcclure") return Kernel::kGemanMcClure;
  throw Error("unknown robust kernel '" + s + "'; known: none, huber, cauchy, geman_mcclure");
}

std::string metric_name(Metric m) {
  return m == Metric::kPointToPoint ? "point_to_point" : "point_to_plane";
}

std::string kernel_name(Kernel k) {
  switch (k) {
    case Kernel::kNone:
      return "none";
    case Kernel::kHuber:
      return "huber";
    case Kernel::kCauchy:
      return "cauchy";
    case Kernel::kGemanMcClure:
      break;
  }
  return "geman_mcclure";
}

std::vector<double> rotate_normals(const Eigen::Isometry3d& T_world_base, const float* n_sensor,
                                   size_t cells) {
  std::vector<double> out(3 * cells);
  const Eigen::Matrix3d R = T_world_base.rotation();
  for (size_t c = 0; c < cells; ++c) {
    const Eigen::Vector3d n =
        R * Eigen::Vector3d(n_sensor[3 * c], n_sensor[3 * c + 1], n_sensor[3 * c + 2]);
    out[3 * c] = n.x();
    out[3 * c + 1] = n.y();
    out[3 * c + 2] = n.z();
  }
  return out;
}

IcpResult register_points(const nn::Engine& engine, const WorldNormals* normals,
                          const double* p_sensor, size_t n, const Eigen::Isometry3d& T_init,
                          const IcpOptions& opt) {
  const nn::BaseSet& bases = engine.bases();
  if (normals && normals->size() != bases.size())
    throw Error("icp: one normal array per base is needed");
  std::vector<TargetBase> targets;
  for (size_t b = 0; b < bases.size(); ++b)
    targets.push_back({bases.base(b).xyz_m.data(), bases.base(b).T_world_base,
                       normals ? (*normals)[b].data() : nullptr});
  return register_points([&engine](const double* q, size_t m, const nn::QueryOptions& o,
                                   nn::QueryResult& r) { engine.query(q, m, o, r); },
                         targets, p_sensor, n, T_init, opt);
}

IcpResult register_points(const SearchFn& search, const std::vector<TargetBase>& targets,
                          const double* p_sensor, size_t n, const Eigen::Isometry3d& T_init,
                          const IcpOptions& opt, SearchState* state) {
  check(opt);
  if (!T_init.matrix().allFinite()) throw Error("icp: the initial pose is not finite");
  const bool plane = opt.metric == Metric::kPointToPlane;
  for (const TargetBase& t : targets)
    if (plane && !t.normal_world && !t.normal_sensor)
      throw Error("icp: point-to-plane needs normals for every base");

  IcpResult res;
  res.T_world_sensor = T_init;
  res.queries = n;
  std::vector<double> q(3 * n);
  SearchState local;
  SearchState& st = state != nullptr ? *state : local;
  nn::QueryOptions qo = search_options(opt, n, st);
  nn::QueryResult nnr;
  Eigen::Isometry3d T = T_init;
  Eigen::Isometry3d T_prev = T_init;  // the pose before T's increment (see update_pose)
  for (int it = 0; it < opt.max_iterations; ++it) {
    auto t0 = Clock::now();
    transform_points(T, p_sensor, n, q.data());
    res.transform_ms += ms_since(t0);
    t0 = Clock::now();
    search_step(search, q.data(), n, qo, nnr, st);
    res.search_ms += ms_since(t0);
    t0 = Clock::now();
    const NormalEquations eq = correspondences(targets, q.data(), n, nnr, opt, res);
    res.iterations = it + 1;
    res.correspondences = eq.used;
    res.rmse_m = eq.used ? std::sqrt(eq.sq_sum / double(eq.used)) : 0;
    if (eq.used < size_t(std::max(opt.min_correspondences, 6))) {
      res.failure = "too few correspondences (" + std::to_string(eq.used) + ")";
      res.solve_ms += ms_since(t0);
      break;
    }
    const Eigen::Matrix<double, 6, 1> xi = solve(eq);
    res.solve_ms += ms_since(t0);
    if (!xi.allFinite() || xi.head<3>().norm() > opt.max_step_rotation_rad ||
        xi.tail<3>().norm() > opt.max_step_translation_m) {
      res.failure = "diverged (increment not finite or beyond the step limits)";
      break;
    }
    if (update_pose(xi, opt, it, T, T_prev)) {
      res.converged = true;
      break;
    }
  }
  if (res.failure.empty()) res.T_world_sensor = T;  // a failed match leaves the pose at T_init
  if (opt.keep_query_details && nnr.n == n) {
    res.query_base.resize(n);
    res.query_dist_m.resize(n);
    for (size_t i = 0; i < n; ++i) {
      const size_t j = i * size_t(nnr.k);
      res.query_base[i] = nnr.found[i] ? nnr.base[j] : -1;
      res.query_dist_m[i] = nnr.found[i] ? float(std::sqrt(nnr.sq_dist_m2[j])) : NAN;
    }
    res.query_computations = nnr.computations;
  }
  return res;
}

}  // namespace lidarnn::icp
