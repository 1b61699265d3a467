// Engine 4 of issue B: the exact scan-order search. Each base's points are regrouped by ring,
// in scan order starting at the smallest real azimuth, into blocks of 8; a query is
// projected into each base's sensor frame and only the blocks whose angular and range bounds
// can still beat the current k-th best are visited. The answer equals BruteForce's bit for bit
// (same sq_dist_m2 on the same world coordinates, same (base, index) tie rule); the bound and
// its proof are at the top of exact_search.cpp.
#pragma once

#include <cstdint>
#include <vector>

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

/// atan2(y, x) in radians by a polynomial (Abramowitz & Stegun 4.4.49): |error| <=
/// kApproxAtan2ErrorRad for every finite (x, y) != 0 (the search widens its angles by that much).
double approx_atan2_rad(double y, double x);
inline constexpr double kApproxAtan2ErrorRad = 1e-7;  // the polynomial's own error: 2e-8

class ExactSearch {
 public:
  explicit ExactSearch(const BaseSet& bases);
  /// q_world: n x 3 row-major. Throws lidarnn::Error on bad options.
  void query(const double* q_world, size_t n, const QueryOptions& opt, QueryResult& out) const;
  double build_ms() const { return build_ms_; }

  static constexpr int kBlock = 8;      ///< points per block: one AVX-512 vector of float64
  static constexpr int kGroup = 8;      ///< blocks per group: a range/elevation check skips 64 points
  static constexpr int kBuckets = 256;  ///< azimuth buckets of a ring's start-block table

  /// Bounds of one block's points as seen from its base's sensor, rounded outwards to float.
  struct Block {
    // az_lo: min real azimuth of this and every later block of the ring (suffix minimum);
    // az_hi: max of this and every earlier block (prefix maximum); both nondecreasing
    float az_lo_rad, az_hi_rad;
    float el_min_rad, el_max_rad;  ///< real elevations
    float r_min_m, r_max_m;        ///< ranges |p| from the sensor origin
    int32_t count;                 ///< valid points (the rest are NaN padding)
    int32_t unused = 0;            ///< keeps a block at 32 bytes
  };
  struct Ring {
    float el_min_rad, el_max_rad, r_min_m, r_max_m;
    // el_lo: min elevation of this and every higher-index ring; el_hi: max of this and every
    // lower-index one (both nondecreasing, so the ring walk can stop early)
    float el_lo_rad, el_hi_rad;
    int32_t first_block, blocks, first_group;
  };
  /// Range and elevation bounds of kGroup consecutive blocks of a ring.
  struct Group {
    float el_min_rad, el_max_rad, r_min_m, r_max_m;
  };
  struct SearchBase {
    double R_bw[9], t_bw[3];  ///< T_base_world, row-major rotation
    double origin_w[3];       ///< the sensor origin in the world frame
    double r_min_m, r_max_m;  ///< range interval of all its points
    double slack_scale_m;     ///< magnitude of its coordinates, for the rounding slack
    std::vector<Ring> rings;
    std::vector<int32_t> start;   ///< rings * kBuckets: first block whose az_hi >= bucket start
  };

 private:
  std::vector<SearchBase> bases_;
  std::vector<Block> blocks_;
  std::vector<Group> groups_;
  // world coordinates and cell index of the blocks' points, block b at [8b, 8b + 8)
  std::vector<double> px_, py_, pz_;
  std::vector<int32_t> cell_;
  double build_ms_ = 0;
};

}  // namespace lidarnn::nn
