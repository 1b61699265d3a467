// Projection of an unorganized cloud (KITTI .bin, PCD, PLY, numpy) onto a rings x columns grid,
// so that the stages written for decoded frames accept the data people already have.
//
//   ring   = index of the nearest vertical angle (ascending, ring 0 lowest) to the point's
//            elevation atan2(z, hypot(x, y)); a point further than half the local ring spacing
//            from it is dropped (a single ring has no spacing and takes every point);
//   column = floor(((az - split) mod 360) / (360 / columns)), az = atan2(-y, x) in [0, 360)
//            (the sensor convention: azimuth grows clockwise seen from above);
//   collision: of the points falling in one cell the one whose azimuth is closest to the column
//            centre stays (ties: lower input index); the others are counted in `collisions`.
//
// Estimation (documented in organize.cpp next to the code):
//   * vertical angles: peaks of a 0.05 deg elevation histogram ranked by prominence, each refined
//     to the mean elevation of the points near it;
//   * columns: the azimuth step between consecutive points of one ring in input order (median,
//     refined to swept azimuth / steps), widened (x1.25 .. x4) while over 0.2 % of the points
//     collide (lens offsets and per-laser azimuth corrections scatter near points across
//     columns); if the step is unreliable (shuffled data), the smallest column count keeping
//     collisions under 1 %.
//
// Given placement (PointPlacement): the ring and/or column of every point may come from the
// data instead (a ring field, the laser order of a KITTI scan, a column field); a value out of
// range drops that point (counted).
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace lidarnn {

/// Upper bound on columns, given or estimated: 0.01 deg, the resolution of azimuth_cdeg.
inline constexpr int kMaxOrganizeColumns = 36000;
/// Upper bound on rings x columns, checked before anything is allocated (given angles and
/// columns) or the columns are estimated (they stay within it): 2^23 cells take 25 bytes each
/// here (210 MB) and 9 more in lidarnn.organize's Frame. The largest sensor grids are far below
/// it (128 rings x 2048 columns: 0.26 M cells; 128 x 36,000: 4.6 M).
inline constexpr size_t kMaxOrganizeCells = size_t{1} << 23;

struct OrganizeResult {
  int rings = 0, columns = 0;
  std::vector<float> xyz_m;           ///< rings * columns * 3, row-major, NaN where invalid
  std::vector<uint8_t> valid;         ///< rings * columns
  std::vector<int32_t> source_index;  ///< input point of each cell, -1 where empty
  int64_t collisions = 0;             ///< points that lost their cell to a better-centred one
  int64_t dropped = 0;                ///< NaN/inf/zero-range or outside the ring range
  int64_t invalid = 0;                ///< of those, NaN/inf/zero-range (no point at all)
  std::vector<int64_t> stamp_ns;      ///< per cell, with PointPlacement::azimuth_period_ns
  bool laser_order = false;           ///< PointPlacement::laser_order found the lasers
  double start_deg = std::numeric_limits<double>::quiet_NaN();  ///< the sweep start used
  std::vector<double> vertical_deg;                             ///< per ring, ascending
};

/// Per-point placement from the data, each null or n entries.
struct PointPlacement {
  /// Row of each point; needs vertical_deg (one entry per row, any order: it is only reported).
  const int32_t* ring = nullptr;
  /// Column of each point; needs columns > 0.
  const int32_t* column = nullptr;
  /// Rows from the laser order (rows_from_laser_order's rule) onto vertical_deg; a cloud not in
  /// laser order places no point (all counted in dropped).
  bool laser_order = false;
  /// Where the lasers' sweeps start (clockwise azimuth, deg); NaN: found from the points
  /// (rows_from_laser_order's rule, 360 trial splits: fit it once per sequence and pass it).
  double laser_start_deg = std::numeric_limits<double>::quiet_NaN();
  /// > 0: OrganizeResult::stamp_ns per cell from its point's azimuth, for a spinning sensor's
  /// cloud that carries no times: the clockwise share of the sweep from where the scan starts
  /// (the first point; in laser order, laser_start_deg), times the period, after
  /// azimuth_start_ns.
  int64_t azimuth_period_ns = 0;
  int64_t azimuth_start_ns = 0;
};

/// Projects n points (xyz: 3 floats each, metres). vertical_deg empty: estimate `rings` angles
/// (rings == 0: as many as the data shows). columns == 0: estimate. split_deg: azimuth of column
/// 0's left edge. Throws lidarnn::Error on invalid arguments and on a grid over
/// kMaxOrganizeCells; degenerate data (n == 0, all NaN) gives an empty grid. `given`: rings
/// and/or columns taken from the data (see PointPlacement).
OrganizeResult organize(const float* xyz, size_t n, const std::vector<double>& vertical_deg,
                        int rings, int columns, double split_deg = 0.0,
                        const PointPlacement& given = {});

/// Rows of the points of a scan stored laser after laser (a KITTI scan): each laser sweeps
/// once around, so the azimuth wraps once per laser. A point belongs to the laser of the wraps
/// before it, less one while it has not yet come back to where the sweeps start (the split
/// leaving each laser's elevations tightest: the first point's laser may start late); each laser
/// goes to the row of `row_deg` nearest its median elevation (row_deg empty: its own index).
struct LaserOrder {
  std::vector<int32_t> row;        ///< per point; empty when the points are not in laser order
  std::vector<double> median_deg;  ///< per laser: its points' median elevation (NaN: none)
  double start_deg = std::numeric_limits<double>::quiet_NaN();  ///< where the sweeps start
};

/// Laser order needs at least 8 lasers of 100 points, nine in ten consecutive steps under 5 deg
/// and at most 1024 wraps; otherwise `row` is empty.
LaserOrder rows_from_laser_order(const float* xyz, size_t n, const std::vector<double>& row_deg);

/// The estimators on their own (also used by organize). elevation_deg: one per usable point.
/// rings == 0: count the clear peaks. Returns ascending angles, possibly fewer than `rings`.
std::vector<double> estimate_vertical_deg(const std::vector<double>& elevation_deg, int rings);

}  // namespace lidarnn
