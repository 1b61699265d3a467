// The paper engine: the paper's search (HA-BFNN, §II-B/C), faithful to it, misses included: walk
// the bases in the sensor's storage order from the query's own position, polling the bases round
// robin, stop at the first candidate within the NNT plus a fixed look-ahead. The semantics and
// their reasons are written out at the top of paper_search.cpp.
#pragma once

#include <vector>

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

class PaperSearch {
 public:
  /// build: the NNT and look-ahead (throws lidarnn::Error when out of range).
  explicit PaperSearch(const BaseSet& bases, const BuildOptions& build = {});
  const BuildOptions& build_options() const { return build_; }

  /// Bare world points (n x 3 row-major): each starts, in every base, at the cell it projects to.
  void query(const double* q_world, size_t n, const QueryOptions& opt, QueryResult& out) const;

  /// A whole organized frame with its pose: every cell starts at its own storage position.
  /// Throws lidarnn::Error unless every base has the frame's shape (one sensor, one split).
  /// Rows of `out` are the frame's cells (ring * columns + column); invalid cells find nothing
  /// and cost nothing. valid may be null (valid wherever xyz is finite).
  void query_frame(const float* xyz_sensor_m, const uint8_t* valid, int rings, int columns,
                   const Eigen::Isometry3d& T_world_query, const QueryOptions& opt,
                   QueryResult& out) const;

  /// The paper's worst case t = p n / (i k) in computations: every valid point of every base.
  static int64_t worst_case_computations(const BaseSet& bases);

  /// World points of a frame's cells, computed exactly as query_frame does (NaN where invalid),
  /// so another engine can be given the very same queries.
  static std::vector<double> frame_to_world(const float* xyz_sensor_m, const uint8_t* valid,
                                            size_t cells, const Eigen::Isometry3d& T_world_query);

  /// Storage position (column * rings + ring) that a bare world point starts at in base b.
  int32_t start_position(size_t b, const double* q_world) const;

 private:
  // One base's valid points in storage order, and where each storage position's walk begins.
  struct Walk {
    std::vector<double> x, y, z;
    std::vector<int32_t> cell;          ///< row-major cell index (the result's index)
    std::vector<int32_t> first_at;      ///< storage position -> first valid point at or after it
    std::vector<double> ring_elev_rad;  ///< median elevation per ring (NaN: ring empty)
    int rings = 0, columns = 0;
    Eigen::Isometry3d T_base_world;
  };
  static constexpr size_t kBlockRounds = 256;  ///< rounds whose distances are computed at once
  // starts[b]: index into walks_[b] of the query's first candidate; d_m2: bases x kBlockRounds
  void search(double qx, double qy, double qz, const int32_t* starts, KBest& best,
              int64_t& computations, double* d_m2) const;

  BuildOptions build_;
  std::vector<Walk> walks_;
};

}  // namespace lidarnn::nn
