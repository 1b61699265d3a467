#include "lidarnn/odometry/base_policy.hpp"

#include <cmath>

namespace lidarnn::odometry {

namespace {
double rotation_deg(const Eigen::Isometry3d& T) {
  return Eigen::AngleAxisd(T.rotation()).angle() * 180.0 / M_PI;
}
}  // namespace

void BasePolicy::mark(cache::FrameCache& cache, EngineSet& engines, int slot,
                      const Eigen::Isometry3d& T_world_sensor) {
  cache.set_pose(slot, T_world_sensor);
  engines.prepare(cache, slot);
  cache.mark_base(slot);
  T_newest_base_ = T_world_sensor;
}

void BasePolicy::found_world(cache::FrameCache& cache, EngineSet& engines, int slot,
                             const Eigen::Isometry3d& T_world_sensor) {
  world_slot_ = slot;
  mark(cache, engines, slot, T_world_sensor);
  have_base_ = true;
}

bool BasePolicy::settle(cache::FrameCache& cache, EngineSet& engines, int slot,
                        const Eigen::Isometry3d& T_world_sensor, size_t queries,
                        size_t correspondences) {
  const Eigen::Isometry3d since = T_newest_base_.inverse() * T_world_sensor;
  const bool moved = since.translation().norm() >= opt_.min_translation_m ||
                     rotation_deg(since) >= opt_.min_rotation_deg;
  const bool good =
      queries > 0 && double(correspondences) >= opt_.min_inlier_fraction * double(queries);
  if (moved && good) {
    mark(cache, engines, slot, T_world_sensor);
    return true;
  }
  cache.clear(slot);
  return false;
}

}  // namespace lidarnn::odometry
