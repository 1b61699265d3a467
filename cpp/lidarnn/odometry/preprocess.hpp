// The matcher's preprocessing: deskew (points moved to the sensor frame at the reference time),
// the range gate and the voxel subsample of the query points, the thinning of a base frame to
// the cells an engine searches, and the normals of those cells for point-to-plane ICP.
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "lidarnn/frame/frame.hpp"
#include "lidarnn/nn/buffer.hpp"
#include "lidarnn/odometry/motion_model.hpp"

namespace lidarnn::odometry {

/// One point per voxel of edge voxel_m (the first in the input order); n x 3 in and out. A point
/// with a non-finite coordinate, or 1e15 voxels or more from the origin, is dropped.
std::vector<double> voxel_subsample(const double* p, size_t n, double voxel_m);
/// The valid cells of an organized frame (xyz_m: cells x 3) that are the first in scan order of
/// their voxel of edge voxel_m (0: every valid cell; with a voxel, cells 1e15 voxels or more from
/// the sensor are dropped too).
std::vector<uint8_t> voxel_thin(const float* xyz_m, const uint8_t* valid, size_t cells,
                                double voxel_m);
/// The same cells as a list, in cell order (0: every valid cell with a finite point).
std::vector<uint32_t> voxel_thin_cells(const float* xyz_m, const uint8_t* valid, size_t cells,
                                       double voxel_m);
/// A base frame's thinned cells and the world voxel of each, computed once per base: what
/// thin_together compares. Keys wrap every 2^21 voxels an axis (419 km at 0.2 m), far beyond
/// the bases one cache holds at once.
struct BaseVoxels {
  std::vector<uint32_t> cells;  ///< the thinned cells, in cell order
  std::vector<uint64_t> keys;   ///< the world voxel of each (kNoVoxel: too far out for one)
  static constexpr uint64_t kNoVoxel = ~uint64_t{0};
};
BaseVoxels base_voxels(const float* xyz_m, std::vector<uint32_t> thinned,
                       const Eigen::Isometry3d& T_world_sensor, double voxel_m);
/// Bases thinned together, in priority order: base b searches a cell of its own thinning only
/// where no earlier base searches a point in the same world voxel, so overlapping bases hold
/// each surface once. Writes each base's searched cells into its grid mask `searched[b]`
/// (cleared first; a cell without a voxel is kept). bases and searched: one per base.
void thin_together(const std::vector<const BaseVoxels*>& bases,
                   const std::vector<uint8_t*>& searched, size_t cells);
/// Unit normals of an organized frame from its grid neighbours: the cross product of the
/// column-direction and ring-direction differences (central where both neighbours are valid and
/// within max_gap_m), NaN where a cell or its neighbours are missing. `cells` (optional): only
/// these cells get a normal, the others NaN.
void organized_normals(const float* xyz_m, const uint8_t* valid, int rings, int columns,
                       float* normal, double max_gap_m = 1.0, const uint8_t* cells = nullptr,
                       int threads = 1);
/// The same for a list of cells (each with a finite point), the others NaN.
void organized_normals(const float* xyz_m, const uint8_t* valid, int rings, int columns,
                       float* normal, double max_gap_m, const uint32_t* wanted, size_t n_wanted,
                       int threads);

/// The query points of a frame, and the deskew of frames and cached grids; keeps its scratch
/// memory from frame to frame.
class Preprocessor {
 public:
  struct Options {
    double voxel_m = 1.0;  ///< query subsampling (0: every point)
    double min_range_m = 0.0, max_range_m = 1e9;
    int threads = 1;  ///< deskew over this many threads (the same points for any number)
  };
  explicit Preprocessor(const Options& o) : opt_(o) {}

  /// The frame's grid deskewed to its reference time over `delta`, one interval's motion.
  /// Valid until the next call.
  const float* deskew(const FrameView& f, const FrameTime& t, const Eigen::Isometry3d& delta);
  /// A cached grid (xyz_m, dt_ns: per cell, after the frame stamp) deskewed to ref_offset_ns
  /// after that stamp over `delta`, one interval of interval_ns. Valid until the next call.
  const float* deskew_grid(const float* xyz_m, const int32_t* dt_ns, size_t cells,
                           const Eigen::Isometry3d& delta, double interval_ns,
                           int64_t ref_offset_ns);
  /// The frame's valid cells (xyz: 3 per cell) inside the range gate, sensor frame, in scan
  /// order, one per voxel: n x 3.
  const std::vector<double>& query_points(const FrameView& f, const float* xyz);

 private:
  Options opt_;
  std::vector<float> grid_;
  std::vector<double> s_, deskewed_, query_;
  nn::Buffer<uint32_t> cells_;    // the usable cells of the frame being subsampled
  size_t expected_voxels_ = 256;  // the voxel set's size for the next subsample
};

}  // namespace lidarnn::odometry
