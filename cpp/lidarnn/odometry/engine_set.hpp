// The engines the odometry searches: one over every base frame, rebuilt when the bases change
// (fewer computations per query: the best so far in one base prunes the others), or one per base
// (a new base costs one base's build; answers merged by nn::query_merged). Each base is thinned
// to one searched cell per voxel, and those cells get the normals point-to-plane ICP uses; the
// bases are then thinned together: a later base searches no world voxel an earlier one does.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/cache/frame_cache.hpp"
#include "lidarnn/icp/icp.hpp"
#include "lidarnn/nn/buffer.hpp"
#include "lidarnn/nn/engine.hpp"
#include "lidarnn/odometry/preprocess.hpp"

namespace lidarnn::odometry {

class EngineSet {
 public:
  struct Options {
    std::string engine = "exact";
    bool combined = true;       ///< one engine over all bases, else one per base
    double base_voxel_m = 0.2;  ///< base thinning (0: every valid cell)
    bool thin_together = true;  ///< a world voxel an earlier base searches: no later one does
    nn::BuildOptions build;     ///< the engines' build parameters (OdometryConfig::nn)
    int threads = 1;            ///< a new base's normals over this many threads
  };
  explicit EngineSet(Options o) : opt_(std::move(o)) {}

  /// Before `slot` is marked a base: the cells its engine will search, from the points the slot
  /// holds, and their normals (taken at the next sync).
  void prepare(const cache::FrameCache& cache, int slot);
  /// The points of `slot` change: its engine and prepared cells go.
  void forget(int slot);
  /// Rebuilds the engines over the cache's bases if they changed since the last sync; true if
  /// it did.
  bool sync(const cache::FrameCache& cache);
  /// The bases changed since the last sync (the next sync rebuilds).
  bool stale(const cache::FrameCache& cache) const {
    return cache.base_generation() != generation_;
  }
  /// The NN search over every base, results' base index into targets().
  void search(const double* q_world, size_t n, const nn::QueryOptions& opt, nn::QueryResult& out);
  /// The bases as ICP sees them, in base order.
  const std::vector<icp::TargetBase>& targets() const { return targets_; }
  /// The frame index of each base, in base order (the order of targets()).
  std::vector<int64_t> base_frames() const {
    std::vector<int64_t> out;
    for (const Base& b : bases_) out.push_back(b.frame_index);
    return out;
  }

 private:
  // Per base frame: its searched cells, their normals and (per-base layout) its engine.
  struct Base {
    int slot = -1;
    int64_t frame_index = -1;  // with the slot: a reused slot is another frame
    uint64_t key = 0;          // this content (points, pose) for the engine's reuse across rebuilds
    std::unique_ptr<nn::Engine> engine;
    nn::Buffer<float> normal_sensor;  // sensor frame (ICP rotates those it uses); NaN unsearched
    BaseVoxels voxels;                // its thinned cells (one per base voxel) and world voxels
    std::vector<uint8_t> searched;    // of those, the cells no earlier base's voxel holds
    std::vector<uint64_t> claims;     // the keys of the bases `searched` was thinned against
    uint64_t searched_key = 0;        // this content and `searched`, for the engine's reuse
    uint64_t engine_key = 0;          // the searched_key `engine` was built on
  };
  struct Prepared {
    int slot = -1;
    int64_t frame_index = -1;
    BaseVoxels voxels;
    nn::Buffer<float> normal_sensor;
  };
  Prepared thin(const cache::FrameCache& cache, int slot, const cache::SlotData& d) const;
  Base make_base(const cache::FrameCache& cache, const cache::FrameCache::Pin& pin);
  void rebuild(const cache::FrameCache& cache);
  void thin_together(size_t cells);
  std::unique_ptr<nn::Engine> make_engine(const std::vector<nn::BaseFrameView>& views,
                                          const nn::Engine* reuse = nullptr) const;

  Options opt_;
  std::vector<Base> bases_;         // oldest frame first, as the cache pins them
  std::vector<Prepared> prepared_;  // of frames marked Base since the last sync
  std::vector<icp::TargetBase> targets_;
  std::vector<const nn::Engine*> engine_ptrs_;
  std::unique_ptr<nn::Engine> combined_;
  uint64_t generation_ = ~uint64_t{0};
  uint64_t next_key_ = 1;
  nn::QueryResult part_;
};

}  // namespace lidarnn::odometry
