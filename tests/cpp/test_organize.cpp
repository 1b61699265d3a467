#include "lidarnn/frame/organize.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"

namespace {

constexpr double kDegToRad = 0.017453292519943295769;

std::vector<double> rs16_angles_deg() {
  std::vector<double> v;
  for (int i = 0; i < 16; ++i) v.push_back(-15.0 + 2.0 * i);
  return v;
}

// VLP-32C: non-uniform, 0.333 deg apart around the horizon.
std::vector<double> vlp32c_angles_deg() {
  return {-25.0, -15.639, -11.31, -8.843, -7.254, -6.148, -5.333, -4.667, -4.0,   -3.667, -3.333,
          -3.0,  -2.667,  -2.333, -2.0,   -1.667, -1.333, -1.0,   -0.667, -0.333, 0.0,    0.333,
          0.667, 1.0,     1.333,  1.667,  2.333,  3.333,  4.667,  7.0,    10.333, 15.0};
}

void push_point(std::vector<float>& xyz, double range_m, double elevation_deg, double azimuth_deg) {
  const double el = elevation_deg * kDegToRad, az = azimuth_deg * kDegToRad;
  // azimuth = atan2(-y, x): clockwise seen from above.
  xyz.push_back(static_cast<float>(range_m * std::cos(el) * std::cos(az)));
  xyz.push_back(static_cast<float>(-range_m * std::cos(el) * std::sin(az)));
  xyz.push_back(static_cast<float>(range_m * std::sin(el)));
}

// A capture in firing order: column by column, every ring per column, 10 % of returns missing,
// azimuth jitter +-jitter * step around the column centre, elevation jitter +-el_jitter_deg.
struct Cloud {
  std::vector<float> xyz;
  std::vector<int> ring, column;  // the cell each point belongs to
};

Cloud make_cloud(const std::vector<double>& angles_deg, int columns, double split_deg,
                 double jitter, double el_jitter_deg, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> range(1.0, 60.0), unit(-1.0, 1.0), keep(0.0, 1.0);
  const double step = 360.0 / columns;
  Cloud c;
  for (int col = 0; col < columns; ++col) {
    for (size_t r = 0; r < angles_deg.size(); ++r) {
      if (keep(rng) < 0.1) continue;
      const double az = split_deg + (col + 0.5 + jitter * unit(rng)) * step;
      push_point(c.xyz, range(rng), angles_deg[r] + el_jitter_deg * unit(rng), az);
      c.ring.push_back(static_cast<int>(r));
      c.column.push_back(col);
    }
  }
  return c;
}

size_t count(const Cloud& c) { return c.ring.size(); }

void expect_exact_cells(const Cloud& c, const lidarnn::OrganizeResult& res) {
  ASSERT_EQ(res.source_index.size(), static_cast<size_t>(res.rings) * res.columns);
  std::vector<int> seen(count(c), 0);
  for (int r = 0; r < res.rings; ++r) {
    for (int col = 0; col < res.columns; ++col) {
      const size_t cell = static_cast<size_t>(r) * res.columns + col;
      const int32_t src = res.source_index[cell];
      ASSERT_EQ(res.valid[cell] != 0, src >= 0);
      if (src < 0) {
        EXPECT_TRUE(std::isnan(res.xyz_m[3 * cell]));
        continue;
      }
      ++seen[static_cast<size_t>(src)];
      EXPECT_EQ(c.ring[static_cast<size_t>(src)], r) << "point " << src;
      EXPECT_EQ(c.column[static_cast<size_t>(src)], col) << "point " << src;
      EXPECT_EQ(res.xyz_m[3 * cell + 2], c.xyz[3 * static_cast<size_t>(src) + 2]);
    }
  }
  EXPECT_TRUE(std::all_of(seen.begin(), seen.end(), [](int s) { return s == 1; }));
}

TEST(Organize, GivenAnglesPlaceEveryPointInItsCell) {
  const Cloud c = make_cloud(rs16_angles_deg(), 1800, 0.0, 0.3, 0.0, 7);
  std::vector<double> shuffled = rs16_angles_deg();
  std::reverse(shuffled.begin(), shuffled.end());  // any order: sorted ascending inside
  const auto res = lidarnn::organize(c.xyz.data(), count(c), shuffled, 0, 1800);
  EXPECT_EQ(res.rings, 16);
  EXPECT_EQ(res.columns, 1800);
  EXPECT_EQ(res.vertical_deg, rs16_angles_deg());
  EXPECT_EQ(res.collisions, 0);
  EXPECT_EQ(res.dropped, 0);
  expect_exact_cells(c, res);
}

TEST(Organize, SplitShiftsColumnZero) {
  const Cloud c = make_cloud(rs16_angles_deg(), 900, 123.4, 0.3, 0.0, 8);
  const auto res = lidarnn::organize(c.xyz.data(), count(c), rs16_angles_deg(), 0, 900, 123.4);
  EXPECT_EQ(res.collisions, 0);
  expect_exact_cells(c, res);
}

TEST(Organize, EstimatesSixteenAnglesAndColumns) {
  const Cloud c = make_cloud(rs16_angles_deg(), 1800, 0.0, 0.1, 0.0, 9);
  for (int rings : {16, 0}) {
    const auto res = lidarnn::organize(c.xyz.data(), count(c), {}, rings, 0);
    ASSERT_EQ(res.rings, 16) << "rings argument " << rings;
    for (int r = 0; r < 16; ++r) EXPECT_NEAR(res.vertical_deg[r], rs16_angles_deg()[r], 0.05);
    EXPECT_EQ(res.columns, 1800);
    EXPECT_EQ(res.collisions, 0);
    EXPECT_EQ(res.dropped, 0);
    expect_exact_cells(c, res);
  }
}

TEST(Organize, EstimatesNonUniformAnglesWithElevationNoise) {
  const Cloud c = make_cloud(vlp32c_angles_deg(), 1800, 0.0, 0.1, 0.02, 10);
  std::vector<double> el;
  for (size_t i = 0; i < count(c); ++i) {
    const float* p = &c.xyz[3 * i];
    el.push_back(std::atan2(p[2], std::hypot(p[0], p[1])) / kDegToRad);
  }
  for (int rings : {32, 0}) {
    const auto angles = lidarnn::estimate_vertical_deg(el, rings);
    ASSERT_EQ(angles.size(), 32u) << "rings argument " << rings;
    for (int r = 0; r < 32; ++r) EXPECT_NEAR(angles[r], vlp32c_angles_deg()[r], 0.05);
  }
  // Asking for fewer rings keeps the most prominent ones, still ascending.
  const auto eight = lidarnn::estimate_vertical_deg(el, 8);
  EXPECT_EQ(eight.size(), 8u);
  EXPECT_TRUE(std::is_sorted(eight.begin(), eight.end()));
}

TEST(Organize, CollisionKeepsPointNearestColumnCentre) {
  // 4 columns of 90 deg: column 0 centre at azimuth 45 deg. Points at 10, 40, 50, 80 deg.
  std::vector<float> xyz;
  for (double az : {10.0, 40.0, 50.0, 80.0}) push_point(xyz, 10.0, 0.0, az);
  auto res = lidarnn::organize(xyz.data(), 4, {0.0}, 0, 4);
  EXPECT_EQ(res.collisions, 3);
  EXPECT_EQ(res.source_index[0], 1);  // 40 and 50 tie at 5 deg: lower index
  EXPECT_EQ(std::count(res.valid.begin(), res.valid.end(), 1), 1);

  xyz.clear();
  for (double az : {80.0, 50.0, 10.0}) push_point(xyz, 10.0, 0.0, az);
  res = lidarnn::organize(xyz.data(), 3, {0.0}, 0, 4);
  EXPECT_EQ(res.collisions, 2);
  EXPECT_EQ(res.source_index[0], 1);
}

TEST(Organize, ShuffledCloudFallsBackToFewCollisions) {
  Cloud c = make_cloud(rs16_angles_deg(), 360, 0.0, 0.3, 0.0, 11);
  const size_t n = count(c);
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), std::mt19937(12));
  std::vector<float> shuffled;
  for (size_t i : order) shuffled.insert(shuffled.end(), &c.xyz[3 * i], &c.xyz[3 * i + 3]);
  const auto res = lidarnn::organize(shuffled.data(), n, rs16_angles_deg(), 0, 0);
  EXPECT_LT(static_cast<double>(res.collisions), 0.01 * static_cast<double>(n));
  EXPECT_GT(res.columns, 360);
  EXPECT_LE(res.columns, lidarnn::kMaxOrganizeColumns);
  const auto fewer = lidarnn::organize(shuffled.data(), n, rs16_angles_deg(), 0, res.columns - 1);
  EXPECT_GE(static_cast<double>(fewer.collisions), 0.01 * static_cast<double>(n));
}

TEST(Organize, DropsUnusableAndOutOfRangePoints) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> xyz = {nan, 1, 1, 1, inf, 1, 0, 0, 0};
  push_point(xyz, 10.0, -17.0, 30.5);  // 2 deg below the lowest ring (spacing 2): out
  push_point(xyz, 10.0, 15.9, 30.5);   // 0.9 deg above the top ring: kept
  push_point(xyz, 10.0, -14.2, 30.5);  // nearer -15 than -13
  const auto res = lidarnn::organize(xyz.data(), 6, rs16_angles_deg(), 0, 360);
  EXPECT_EQ(res.dropped, 4);
  ASSERT_EQ(std::count(res.valid.begin(), res.valid.end(), 1), 2);
  EXPECT_EQ(res.source_index[15 * 360 + 30], 4);
  EXPECT_EQ(res.source_index[0 * 360 + 30], 5);
}

TEST(Organize, DegenerateInputsGiveEmptyGrids) {
  auto res = lidarnn::organize(nullptr, 0, {}, 0, 0);
  EXPECT_EQ(res.rings, 0);
  EXPECT_EQ(res.columns, 0);
  EXPECT_TRUE(res.valid.empty());

  res = lidarnn::organize(nullptr, 0, rs16_angles_deg(), 0, 0);
  EXPECT_EQ(res.rings, 16);
  EXPECT_EQ(res.columns, 0);
  EXPECT_TRUE(res.valid.empty());

  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<float> all_nan(30, nan);
  res = lidarnn::organize(all_nan.data(), 10, {}, 16, 0);
  EXPECT_EQ(res.rings, 0);
  EXPECT_EQ(res.dropped, 10);
  EXPECT_TRUE(res.valid.empty());

  std::vector<float> one;
  push_point(one, 5.0, 1.0, 100.0);
  res = lidarnn::organize(one.data(), 1, {}, 0, 0);  // one point is no clear peak
  EXPECT_EQ(res.rings, 0);
  EXPECT_EQ(res.dropped, 1);
  res = lidarnn::organize(one.data(), 1, {}, 1, 0);
  ASSERT_EQ(res.rings, 1);
  EXPECT_NEAR(res.vertical_deg[0], 1.0, 1e-4);
  EXPECT_EQ(res.columns, 1);
  EXPECT_EQ(res.source_index, std::vector<int32_t>{0});
}

TEST(Organize, RejectsInvalidArguments) {
  std::vector<float> one;
  push_point(one, 5.0, 1.0, 100.0);
  EXPECT_THROW(lidarnn::organize(one.data(), 1, {}, -1, 0), lidarnn::Error);
  EXPECT_THROW(lidarnn::organize(one.data(), 1, {}, 0, -5), lidarnn::Error);
  EXPECT_THROW(lidarnn::organize(one.data(), 1, {}, 0, lidarnn::kMaxOrganizeColumns + 1),
               lidarnn::Error);
  EXPECT_THROW(lidarnn::organize(one.data(), 1, {1.0, 1.0}, 0, 10), lidarnn::Error);
  EXPECT_THROW(lidarnn::organize(one.data(), 1, {std::nan("")}, 0, 10), lidarnn::Error);
  EXPECT_THROW(lidarnn::organize(one.data(), 1, {0.0}, 0, 10, INFINITY), lidarnn::Error);
}

}  // namespace

// rings x columns is checked before anything is allocated: 10^4 given angles at 36,000 columns
// took 8.6 GB, 10^5 ended in std::bad_alloc.
TEST(Organize, GridOverTheCellLimitIsAnErrorBeforeAllocation) {
  std::vector<float> xyz;
  for (int i = 0; i < 1000; ++i) {
    const double a = i * 0.0061;
    xyz.insert(xyz.end(),
               {float(10 * std::cos(a)), float(-10 * std::sin(a)), float(0.01 * (i % 50))});
  }
  for (const size_t n : {size_t{10000}, size_t{100000}}) {
    std::vector<double> angles(n);
    for (size_t k = 0; k < n; ++k) angles[k] = -15.0 + 30.0 * double(k) / double(n);
    try {
      lidarnn::organize(xyz.data(), 1000, angles, 0, lidarnn::kMaxOrganizeColumns);
      ADD_FAILURE() << n << " rings accepted";
    } catch (const lidarnn::Error& e) {
      EXPECT_NE(std::string(e.what()).find("exceeds the limit of 8388608 cells"), std::string::npos)
          << e.what();
    }
    // estimated columns stay within the limit
    const lidarnn::OrganizeResult r = lidarnn::organize(xyz.data(), 1000, angles, 0, 0);
    EXPECT_LE(size_t(r.rings) * size_t(r.columns), lidarnn::kMaxOrganizeCells);
  }
  const std::vector<double> angles(1, 0.0);  // a grid under the limit is fine
  EXPECT_EQ(lidarnn::organize(xyz.data(), 1000, angles, 0, lidarnn::kMaxOrganizeColumns).columns,
            lidarnn::kMaxOrganizeColumns);
}

TEST(Organize, GivenRingsAndColumnsPlaceEveryPointThere) {
  // elevations 0.9 deg off their ring (past half the 2 deg spacing): only a given ring keeps
  // them in place; a given column overrides the azimuth
  Cloud c = make_cloud(rs16_angles_deg(), 900, 0.0, 0.3, 0.9, 21);
  const size_t n = count(c);
  std::vector<int32_t> ring(c.ring.begin(), c.ring.end()), column(n);
  for (size_t i = 0; i < n; ++i) column[i] = (c.column[i] + 7) % 900;
  ring[0] = 16;  // out of range: dropped
  lidarnn::PointPlacement given{ring.data(), column.data()};
  const auto res = lidarnn::organize(c.xyz.data(), n, rs16_angles_deg(), 0, 900, 0.0, given);
  EXPECT_EQ(res.rings, 16);
  EXPECT_EQ(res.columns, 900);
  EXPECT_EQ(res.dropped, 1);
  EXPECT_EQ(res.collisions, 0);
  for (size_t i = 1; i < n; ++i) {
    const size_t cell = static_cast<size_t>(ring[i]) * 900 + static_cast<size_t>(column[i]);
    ASSERT_EQ(res.source_index[cell], static_cast<int32_t>(i));
  }
  EXPECT_THROW(lidarnn::organize(c.xyz.data(), n, {}, 0, 900, 0.0, given), lidarnn::Error);
  EXPECT_THROW(lidarnn::organize(c.xyz.data(), n, rs16_angles_deg(), 0, 0, 0.0, given),
               lidarnn::Error);
}

TEST(Organize, EstimatedColumnsWidenWhilePointsCollide) {
  // every 8th point seen 0.7 columns later (a near point through the lens offset): the
  // firing step's 900 columns lose many, a widened grid (x1.25 .. x4) fewer
  Cloud c = make_cloud(rs16_angles_deg(), 900, 0.0, 0.2, 0.0, 31);
  const size_t n = count(c);
  const double turn = -0.7 * 0.4 * kDegToRad;  // clockwise azimuth: rotate by -angle about z
  for (size_t i = 0; i < n; i += 8) {
    const double x = c.xyz[3 * i], y = c.xyz[3 * i + 1];
    c.xyz[3 * i] = static_cast<float>(x * std::cos(turn) - y * std::sin(turn));
    c.xyz[3 * i + 1] = static_cast<float>(x * std::sin(turn) + y * std::cos(turn));
  }
  const auto at_step = lidarnn::organize(c.xyz.data(), n, rs16_angles_deg(), 0, 900);
  EXPECT_GT(static_cast<double>(at_step.collisions), 0.01 * static_cast<double>(n));
  const auto res = lidarnn::organize(c.xyz.data(), n, rs16_angles_deg(), 0, 0);
  EXPECT_GT(res.columns, 900);
  EXPECT_LE(res.columns, 3700);  // at most x4 of the step (~902 here)
  EXPECT_LT(res.collisions, at_step.collisions);
}

TEST(Organize, LaserOrderFindsEveryLaserAndTheSweepStart) {
  // 16 lasers stored one after another in an interleaved id order, each sweeping 900 columns
  // clockwise from 180 deg; the first laser has no return over its first 40 columns, so the
  // scan's first point is not where the sweeps start
  const std::vector<double> angles = rs16_angles_deg();
  const int ids[16] = {0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15};
  std::vector<float> xyz;
  std::vector<int32_t> want;
  for (int k = 0; k < 16; ++k) {
    for (int col = (k == 0 ? 40 : 0); col < 900; ++col) {
      push_point(xyz, 10.0 + (col % 7), angles[static_cast<size_t>(ids[k])],
                 180.0 + (col + 0.5) * 0.4);
      want.push_back(ids[k]);  // angles ascend: the row is the id here
    }
  }
  const size_t n = want.size();
  const auto order = lidarnn::rows_from_laser_order(xyz.data(), n, angles);
  ASSERT_EQ(order.row.size(), n);
  EXPECT_EQ(order.row, want);
  EXPECT_NEAR(order.start_deg, 180.0, 0.5);
  lidarnn::PointPlacement given;
  given.laser_order = true;
  given.azimuth_period_ns = 100'000'000;
  const auto res = lidarnn::organize(xyz.data(), n, angles, 0, 900, 0.0, given);
  EXPECT_TRUE(res.laser_order);
  EXPECT_EQ(res.collisions + res.dropped, 0);
  // times from the sweep start: the column at 180 + 0.2 deg is 0.5 / 900 of a period in
  const size_t cell = 3 * 900 + 450;  // row 3, column 450 (azimuth 180.2 deg)
  ASSERT_TRUE(res.valid[cell]);
  EXPECT_NEAR(static_cast<double>(res.stamp_ns[cell]), 0.5 / 900 * 1e8, 0.01 * 1e8 / 900);
  // shuffled: no laser order
  std::vector<float> shuffled(xyz);
  std::mt19937 rng(5);
  for (size_t i = n - 1; i > 0; --i) {
    const size_t j = rng() % (i + 1);
    std::swap_ranges(&shuffled[3 * i], &shuffled[3 * i + 3], &shuffled[3 * j]);
  }
  EXPECT_TRUE(lidarnn::rows_from_laser_order(shuffled.data(), n, angles).row.empty());
}
