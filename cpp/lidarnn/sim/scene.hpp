// Scenes for the built-in simulator: a few primitive kinds with exact analytic ray intersections
// (no meshes), so the simulator's ground truth is exact to floating point.
#pragma once

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include <Eigen/Core>

namespace lidarnn::sim {

struct Ground {};  ///< the plane z = 0 (world frame, z up)

struct Box {  ///< axis-aligned solid
  Eigen::Vector3d min_m, max_m;
};

struct Cylinder {  ///< vertical solid (pole, pillar, trunk), flat caps at z0 and z1
  double cx_m = 0, cy_m = 0, radius_m = 0.1, z0_m = 0, z1_m = 1;
};

struct Wall {  ///< vertical rectangle of zero thickness between two xy end points (any yaw)
  Eigen::Vector2d a_m, b_m;
  double z0_m = 0, z1_m = 1;
};

using Shape = std::variant<Ground, Box, Cylinder, Wall>;

struct Primitive {
  Shape shape;
  uint8_t reflectivity = 100;  ///< reported as the return's intensity (calibrated reflectivity)
  bool translucent = false;    ///< glass, fence, foliage: weak first return, the ray goes on
};

struct Echo {
  double range_m = 0;
  uint8_t intensity = 0;
  int primitive = -1;  ///< index into Scene::primitives()
};

/// Result of one ray: `count` = 0 (nothing within range), 1, or 2 (the first hit is translucent and
/// another primitive lies behind it within range; the translucent one's own far side is not a
/// second return).
struct Hit {
  int count = 0;
  Echo first, second;

  /// The echo a strongest-return sensor reports (the first on a tie).
  const Echo& strongest() const {
    return count == 2 && second.intensity > first.intensity ? second : first;
  }
};

class Scene {
 public:
  int add(const Shape& shape, uint8_t reflectivity, bool translucent = false);
  const std::vector<Primitive>& primitives() const { return prims_; }

  /// `dir` must be a unit vector (ranges are then in metres). Hits closer than 1 nm are ignored,
  /// so a ray may start on a surface.
  Hit raycast(const Eigen::Vector3d& origin_m, const Eigen::Vector3d& dir,
              double max_range_m) const;

  /// Built-in scenes: "street" (200 m street along +x from x = -50 m: ground, buildings both sides
  /// beyond |y| = 10 m, parked cars at |y| ~ 4.5 m, poles at |y| = 7.5 m, translucent fences at
  /// y = +8.5 m for x in [-10, 35] and near y = -8 m for x in [40, 60]) and "room" (x in [-6, 8],
  /// y in [-5, 5], 3 m ceiling, furniture off the corridor |y| < 1.2 m, a pillar, a glass
  /// partition). The same seed gives the same scene on every platform (std::mt19937 output is
  /// fully specified; the distributions here are our own). Throws lidarnn::Error on other names.
  static Scene make(const std::string& name, uint32_t seed);

 private:
  std::vector<Primitive> prims_;
};

}  // namespace lidarnn::sim
