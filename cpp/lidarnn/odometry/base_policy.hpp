// When a frame becomes a base: the first frame always (it defines the world), a registered frame
// when it moved far enough from the newest base and its match used enough of the frame; any
// other frame's slot is cleared. Marking a base can drop the one farthest away (the cache's
// max_bases).
#pragma once

#include <Eigen/Geometry>
#include <cstddef>

#include "lidarnn/cache/frame_cache.hpp"
#include "lidarnn/odometry/engine_set.hpp"

namespace lidarnn::odometry {

class BasePolicy {
 public:
  struct Options {
    double min_translation_m = 1.5;    ///< translation from the newest base that makes a candidate
    double min_rotation_deg = 5.0;     ///< or rotation from it
    double min_inlier_fraction = 0.2;  ///< and the match must have used this many queries
  };
  explicit BasePolicy(const Options& o) : opt_(o) {}

  bool have_base() const { return have_base_; }
  /// The slot of the first frame, the world.
  int world_slot() const { return world_slot_; }
  /// The first frame, at T_world_sensor, becomes the world and the first base.
  void found_world(cache::FrameCache& cache, EngineSet& engines, int slot,
                   const Eigen::Isometry3d& T_world_sensor);
  /// A registered frame at T_world_sensor becomes a base, or its slot is cleared; true: a base.
  bool settle(cache::FrameCache& cache, EngineSet& engines, int slot,
              const Eigen::Isometry3d& T_world_sensor, size_t queries, size_t correspondences);
  /// The newest base's pose changed (deskewed once the first motion is known).
  void move_newest(const Eigen::Isometry3d& T) { T_newest_base_ = T; }

 private:
  void mark(cache::FrameCache& cache, EngineSet& engines, int slot,
            const Eigen::Isometry3d& T_world_sensor);

  Options opt_;
  Eigen::Isometry3d T_newest_base_ = Eigen::Isometry3d::Identity();
  bool have_base_ = false;
  int world_slot_ = -1;
};

}  // namespace lidarnn::odometry
