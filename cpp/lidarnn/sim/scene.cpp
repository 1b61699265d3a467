#include "lidarnn/sim/scene.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <utility>

#include "lidarnn/error.hpp"

namespace lidarnn::sim {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kMinT = 1e-9;  // lets a ray start on a surface without hitting it again

// Each function returns the smallest ray parameter t > t_min where the ray meets the primitive's
// surface, or +inf.

double intersect(const Ground&, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min) {
  if (d.z() == 0) return kInf;
  const double t = -o.z() / d.z();
  return t > t_min ? t : kInf;
}

double intersect(const Box& b, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min) {
  double t_near = -kInf, t_far = kInf;
  for (int i = 0; i < 3; ++i) {
    if (d[i] == 0) {
      if (o[i] < b.min_m[i] || o[i] > b.max_m[i]) return kInf;
      continue;
    }
    double t0 = (b.min_m[i] - o[i]) / d[i], t1 = (b.max_m[i] - o[i]) / d[i];
    if (t0 > t1) std::swap(t0, t1);
    t_near = std::max(t_near, t0);
    t_far = std::min(t_far, t1);
  }
  if (t_near > t_far) return kInf;
  if (t_near > t_min) return t_near;
  return t_far > t_min ? t_far : kInf;  // origin inside: the inner face (a room as a box)
}

double intersect(const Cylinder& c, const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                 double t_min) {
  double best = kInf;
  const double px = o.x() - c.cx_m, py = o.y() - c.cy_m;
  const double a = d.x() * d.x() + d.y() * d.y();
  if (a > 0) {
    const double half_b = px * d.x() + py * d.y();
    const double cc = px * px + py * py - c.radius_m * c.radius_m;
    const double disc = half_b * half_b - a * cc;
    if (disc >= 0) {
      const double sq = std::sqrt(disc);
      for (double t : {(-half_b - sq) / a, (-half_b + sq) / a}) {
        const double z = o.z() + t * d.z();
        if (t > t_min && t < best && z >= c.z0_m && z <= c.z1_m) best = t;
      }
    }
  }
  if (d.z() != 0) {
    for (double zc : {c.z0_m, c.z1_m}) {
      const double t = (zc - o.z()) / d.z();
      const double x = px + t * d.x(), y = py + t * d.y();
      if (t > t_min && t < best && x * x + y * y <= c.radius_m * c.radius_m) best = t;
    }
  }
  return best;
}

double intersect(const Wall& w, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min) {
  const Eigen::Vector2d u = w.b_m - w.a_m;
  const double len = u.norm();
  if (len == 0) return kInf;
  const Eigen::Vector2d n(-u.y() / len, u.x() / len);
  const double denom = n.x() * d.x() + n.y() * d.y();
  if (denom == 0) return kInf;
  const Eigen::Vector2d oa = w.a_m - o.head<2>();
  const double t = n.dot(oa) / denom;
  if (!(t > t_min)) return kInf;
  const Eigen::Vector2d p = o.head<2>() + t * d.head<2>() - w.a_m;
  const double along = p.dot(u) / len;
  const double z = o.z() + t * d.z();
  if (along < 0 || along > len || z < w.z0_m || z > w.z1_m) return kInf;
  return t;
}

// Portable uniform draws: std::uniform_real_distribution differs between standard libraries.
class Uniform {
 public:
  explicit Uniform(uint32_t seed) : rng_(seed) {}
  double operator()(double lo, double hi) { return lo + (hi - lo) * (rng_() / 4294967296.0); }
  uint8_t refl(int lo, int hi) { return static_cast<uint8_t>(std::lround((*this)(lo, hi))); }

 private:
  std::mt19937 rng_;
};

Scene make_street(uint32_t seed) {
  Uniform u(seed);
  Scene s;
  constexpr double x_begin_m = -50, x_end_m = 150;  // 200 m of street
  s.add(Ground{}, 40);
  for (double side : {1.0, -1.0}) {
    // Buildings: a row of blocks with occasional gaps (alleys).
    for (double x = x_begin_m; x < x_end_m;) {
      const double len = std::min(u(8, 25), x_end_m - x);
      const double y0 = 10 + u(0, 1.5), depth = u(8, 15), height = u(6, 30);
      const double y_in = side * y0, y_out = side * (y0 + depth);
      s.add(Box{{x, std::min(y_in, y_out), 0}, {x + len, std::max(y_in, y_out), height}},
            u.refl(60, 160));
      const double gap = u(0, 4);
      x += len + (gap < 1.5 ? 0 : gap);
    }
    // Parked cars along the kerb.
    for (double x = x_begin_m + 5 + u(0, 10); x < x_end_m - 5; x += u(6, 20)) {
      const double yc = side * (4.5 + u(-0.2, 0.2));
      s.add(Box{{x, yc - 0.9, 0}, {x + 4.5, yc + 0.9, 1.5}}, u.refl(20, 220));
    }
    // Street lights / sign poles on the pavement.
    for (double x = x_begin_m + 5 + u(0, 10); x < x_end_m - 5; x += u(15, 25))
      s.add(Cylinder{x, side * 7.5, u(0.08, 0.15), 0, u(5, 9)}, 180);
  }
  // Translucent fences at fixed places (tests rely on them): one along the street, one at a yaw.
  s.add(Wall{{-10, 8.5}, {35, 8.5}, 0, 2.0}, 12, true);
  s.add(Wall{{40, -8.0}, {60, -9.5}, 0, 1.8}, 10, true);
  return s;
}

Scene make_room(uint32_t seed) {
  Uniform u(seed);
  Scene s;
  constexpr double x0 = -6, x1 = 8, y0 = -5, y1 = 5, h = 3.0;
  s.add(Ground{}, 60);
  s.add(Wall{{x0, y0}, {x1, y0}, 0, h}, u.refl(100, 200));
  s.add(Wall{{x1, y0}, {x1, y1}, 0, h}, u.refl(100, 200));
  s.add(Wall{{x1, y1}, {x0, y1}, 0, h}, u.refl(100, 200));
  s.add(Wall{{x0, y1}, {x0, y0}, 0, h}, u.refl(100, 200));
  s.add(Box{{x0, y0, h}, {x1, y1, h + 0.05}}, 150);  // ceiling slab
  // Furniture off the central corridor |y| < 1.2 m that a trajectory along x uses.
  for (int i = 0; i < 6; ++i) {
    const double side = i % 2 ? 1.0 : -1.0;
    const double sx = u(0.5, 2.0), sy = u(0.5, 1.5), sz = u(0.4, 2.2);
    const double x = u(x0 + 0.2, x1 - 0.2 - sx);
    const double y_in = 1.2 + u(0, 3.8 - 1.2 - sy);
    const double ya = side * y_in, yb = side * (y_in + sy);
    s.add(Box{{x, std::min(ya, yb), 0}, {x + sx, std::max(ya, yb), sz}}, u.refl(30, 220));
  }
  const double pillar_x = u(-4, 6), pillar_side = u(0, 1) < 0.5 ? -1 : 1;
  s.add(Cylinder{pillar_x, pillar_side * u(2, 4), 0.25, 0, h}, 120);
  s.add(Wall{{2, 2}, {5, 3.5}, 0, 2.5}, 8, true);  // glass partition
  return s;
}

}  // namespace

int Scene::add(const Shape& shape, uint8_t reflectivity, bool translucent) {
  prims_.push_back({shape, reflectivity, translucent});
  return static_cast<int>(prims_.size()) - 1;
}

Hit Scene::raycast(const Eigen::Vector3d& origin_m, const Eigen::Vector3d& dir,
                   double max_range_m) const {
  // Nearest hit beyond t_min, skipping one primitive (a translucent one already passed).
  auto nearest = [&](double t_min, int skip) {
    Echo e;
    double best = kInf;
    for (size_t i = 0; i < prims_.size(); ++i) {
      if (static_cast<int>(i) == skip) continue;
      const double t =
          std::visit([&](const auto& shape) { return intersect(shape, origin_m, dir, t_min); },
                     prims_[i].shape);
      if (t < best) {
        best = t;
        e = {t, prims_[i].reflectivity, static_cast<int>(i)};
      }
    }
    return best <= max_range_m ? e : Echo{};
  };
  Hit h;
  h.first = nearest(kMinT, -1);
  if (h.first.primitive < 0) return h;
  h.count = 1;
  if (!prims_[h.first.primitive].translucent) return h;
  h.second = nearest(h.first.range_m + kMinT, h.first.primitive);
  if (h.second.primitive >= 0) h.count = 2;
  return h;
}

Scene Scene::make(const std::string& name, uint32_t seed) {
  if (name == "street") return make_street(seed);
  if (name == "room") return make_room(seed);
  throw Error("unknown simulator scene '" + name + "' (known: street, room)");
}

}  // namespace lidarnn::sim
