#include "lidarnn/frame/organize.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>
#include <string>

#include "lidarnn/error.hpp"

namespace lidarnn {
namespace {

constexpr double kRadToDeg = 57.295779513082320876798;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Elevation histogram: bins much narrower than any ring spacing (VLP-32C: 0.33 deg), peaks at
// least 0.2 deg apart count as separate rings.
constexpr double kBinDeg = 0.05;
constexpr int kMinSeparationBins = 4;
// Azimuth steps below this are a second return of the same firing, not a step.
constexpr double kMinStepDeg = 1e-3;
constexpr double kMaxCollisionFraction = 0.01;
// Widening the firing step's columns stops at this share of colliding points: the estimate is
// fitted on one cloud and must hold for the next ones (a 1 % fit gave 2.4 % on the next
// clouds of the garage HDL-32 sequence).
constexpr double kWidenCollisionFraction = 0.002;

struct Polar {
  int32_t index;  // input point
  double elevation_deg, azimuth_deg;
};

[[gnu::noinline]] double wrap360_far(double deg) {
  double r = std::fmod(deg, 360.0);
  if (r < 0.0) r += 360.0;
  return r >= 360.0 ? 0.0 : r;  // -1e-17 + 360 rounds to 360
}

// Angles here lie within a turn of [0, 360): fmod (slow, once per point per use) only past it.
inline double wrap360(double deg) {
  if (deg >= 0.0 && deg < 360.0) return deg;
  if (deg >= -360.0 && deg < 0.0) {
    const double r = deg + 360.0;
    return r >= 360.0 ? 0.0 : r;
  }
  if (deg >= 360.0 && deg < 720.0) return deg - 360.0;
  return wrap360_far(deg);
}

// Index of the nearest angle (ties: lower), or -1 further than half the local spacing.
int nearest_ring(const std::vector<double>& v, double el) {
  const size_t r = v.size();
  if (r == 0) return -1;
  if (r == 1) return 0;
  const size_t hi = static_cast<size_t>(std::lower_bound(v.begin(), v.end(), el) - v.begin());
  if (hi == 0) return v[0] - el <= 0.5 * (v[1] - v[0]) ? 0 : -1;
  if (hi == r) return el - v[r - 1] <= 0.5 * (v[r - 1] - v[r - 2]) ? static_cast<int>(r - 1) : -1;
  return static_cast<int>(el - v[hi - 1] <= v[hi] - el ? hi - 1 : hi);
}

struct Placement {
  int column;
  double off_centre_deg;
};

// The column of an azimuth on a grid of `columns` from split_deg, and how far off its centre.
// The step is computed once per grid: in a loop that also writes the result's arrays, the
// compiler reloaded the column count and divided anew for every point.
struct ColumnGrid {
  double split_deg, step;
  int columns;
  ColumnGrid(double split, int cols) : split_deg(split), step(360.0 / cols), columns(cols) {}
  Placement place(double azimuth_deg) const {
    const double rel = wrap360(azimuth_deg - split_deg);
    const int col = std::min(static_cast<int>(rel / step), columns - 1);
    return {col, std::fabs(rel - (col + 0.5) * step)};
  }
};

// Columns from the azimuth step between consecutive points of one ring in input order (captures
// are stored in firing order). Unreliable, returns 0, when fewer than 8 steps exist or
// fewer than half of them lie within 25 % of the median (shuffled or resampled data).
int columns_from_steps(const std::vector<Polar>& pts, const std::vector<int>& ring_of, int rings) {
  std::vector<double> last(static_cast<size_t>(rings), kNaN);
  std::vector<double> steps;
  steps.reserve(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    if (ring_of[i] < 0) continue;
    double& prev = last[static_cast<size_t>(ring_of[i])];
    if (!std::isnan(prev)) {
      double d = wrap360(pts[i].azimuth_deg - prev);
      d = std::min(d, 360.0 - d);  // either sense of rotation
      if (d > kMinStepDeg) steps.push_back(d);
    }
    prev = pts[i].azimuth_deg;
  }
  if (steps.size() < 8) return 0;
  const auto mid = steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2);
  std::nth_element(steps.begin(), mid, steps.end());
  const double median = *mid;
  const auto near = std::count_if(steps.begin(), steps.end(), [median](double s) {
    return std::fabs(s - median) <= 0.25 * median;
  });
  if (2 * static_cast<size_t>(near) < steps.size()) return 0;
  // The median of noisy steps sits off the true step (missing returns skew it), so refine to
  // sum(step) / sum(multiple) over the steps near 1..4 multiples: the jitter of consecutive
  // azimuths cancels in the sum, which 360 / step needs (1800 columns: 0.03 % accuracy).
  double step = median;
  for (int iter = 0; iter < 3; ++iter) {
    double swept = 0.0, multiples = 0.0;
    for (double s : steps) {
      const double k = std::round(s / step);
      if (k < 1.0 || k > 4.0 || std::fabs(s - k * step) > 0.25 * step) continue;
      swept += s;
      multiples += k;
    }
    step = swept / multiples;  // the steps near the median count, so multiples > 0
  }
  const long columns = std::lround(360.0 / step);
  return columns >= 1 && columns <= kMaxOrganizeColumns ? static_cast<int>(columns) : 0;
}

int64_t count_collisions(const std::vector<Polar>& pts, const std::vector<int>& ring_of, int rings,
                         int columns, double split_deg) {
  std::vector<uint8_t> taken(static_cast<size_t>(rings) * static_cast<size_t>(columns), 0);
  int64_t collisions = 0;
  const ColumnGrid grid(split_deg, columns);
  for (size_t i = 0; i < pts.size(); ++i) {
    if (ring_of[i] < 0) continue;
    const size_t cell = static_cast<size_t>(ring_of[i]) * static_cast<size_t>(columns) +
                        static_cast<size_t>(grid.place(pts[i].azimuth_deg).column);
    collisions += taken[cell];
    taken[cell] = 1;
  }
  return collisions;
}

// Fallback when the data carries no firing order: the smallest column count whose collisions
// stay under 1 % of the placed points, by bisection (collisions fall almost monotonically with
// the column count); max_columns if none does.
int columns_for_collisions(const std::vector<Polar>& pts, const std::vector<int>& ring_of,
                           int rings, int64_t placed, double split_deg, int max_columns) {
  const auto ok = [&](int c) {
    const int64_t coll = count_collisions(pts, ring_of, rings, c, split_deg);
    return coll == 0 || static_cast<double>(coll) < kMaxCollisionFraction * placed;
  };
  int lo = 1, hi = max_columns;
  if (!ok(hi)) return hi;
  while (lo < hi) {
    const int mid = lo + (hi - lo) / 2;
    if (ok(mid))
      hi = mid;
    else
      lo = mid + 1;
  }
  return lo;
}

// Estimated columns from the firing step, widened while too many points collide: a near point
// seen through a lens off the rotation axis, or a laser with its own azimuth correction, lands
// up to a few columns from its firing's. The first of x1, x1.25, x1.5, x2, x3, x4 under 0.2 %
// (else the one with the fewest collisions) within max_columns.
int widen_for_collisions(const std::vector<Polar>& pts, const std::vector<int>& ring_of, int rings,
                         int64_t placed, double split_deg, int columns, int max_columns) {
  int best = columns;
  int64_t best_coll = std::numeric_limits<int64_t>::max();
  for (double factor : {1.0, 1.25, 1.5, 2.0, 3.0, 4.0}) {
    const int c = static_cast<int>(std::lround(columns * factor));
    if (c > max_columns) break;
    const int64_t coll = count_collisions(pts, ring_of, rings, c, split_deg);
    if (coll < best_coll) best = c, best_coll = coll;
    if (static_cast<double>(coll) <= kWidenCollisionFraction * placed) break;
  }
  return best;
}

void check_grid(size_t rings, size_t columns) {
  if (rings * columns <= kMaxOrganizeCells) return;  // a vector's size times <= 36,000: fits
  throw Error("organize: a " + std::to_string(rings) + " x " + std::to_string(columns) + " grid (" +
              std::to_string(rings * columns) + " cells) exceeds the limit of " +
              std::to_string(kMaxOrganizeCells) + " cells (kMaxOrganizeCells)");
}

// Most columns the cell limit leaves for `rings` (>= 1).
int max_columns_for(int rings) {
  const size_t fit = kMaxOrganizeCells / static_cast<size_t>(std::max(rings, 1));
  return static_cast<int>(std::min<size_t>(kMaxOrganizeColumns, std::max<size_t>(fit, 1)));
}

constexpr int kMinOrderLasers = 8;
constexpr size_t kMinLaserPoints = 100;
constexpr int kMaxOrderWraps = 1024;

// atan2 within 2.5e-7 rad (1.4e-5 deg, far below a ring spacing or a column of 0.1 deg) at a
// fraction of libm's cost, which was half the time of projecting a 120,000-point scan: atan on
// [0, 1] by a degree-13 odd polynomial (least-squares fit with error weighting), then octants.
inline double fast_atan2(double y, double x) {
  const double ax = std::fabs(x), ay = std::fabs(y);
  const double hi = std::max(ax, ay), lo = std::min(ax, ay);
  // hi = 0 means lo = 0: 0 / DBL_MIN is 0, and every nonzero hi (from a float) exceeds DBL_MIN
  const double a = lo / std::max(hi, std::numeric_limits<double>::min()), s = a * a;
  double r = a * (0.999996117133194 +
                  s * (-0.33317387361727596 +
                       s * (0.19807998027669904 +
                            s * (-0.1323405931713908 +
                                 s * (0.0796370828007231 +
                                      s * (-0.03361605950650594 + s * 0.006815761401447046))))));
  // the octants as selected constants times r (c - r is c + -1 * r exactly; r >= +0, so
  // 0 + 1 * r is r): a ternary over arithmetic keeps the compiler from vectorizing
  const bool above = ay > ax, behind = x < 0.0;
  r = (above ? 1.5707963267948966 : 0.0) + (above ? -1.0 : 1.0) * r;
  r = (behind ? 3.141592653589793 : 0.0) + (behind ? -1.0 : 1.0) * r;
  return (y < 0.0 ? -1.0 : 1.0) * r;
}

// Usable points (finite, not at the origin) with their elevation and clockwise azimuth, in
// input order; `invalid` counts the others. The angles of a block of points are computed first
// in a loop without branches, which the compiler vectorizes (one point at a time: 16 ns a point,
// a third of organizing a 64-beam scan), then the usable ones kept.
std::vector<Polar> polar_points(const float* xyz, size_t n, int64_t& invalid) {
  std::vector<Polar> pts;
  pts.reserve(n);
  constexpr size_t kBlock = 256;
  double el[kBlock], az[kBlock];
  uint8_t ok[kBlock];
  for (size_t b = 0; b < n; b += kBlock) {
    const size_t m = std::min(kBlock, n - b);
    const float* p = xyz + 3 * b;
    for (size_t i = 0; i < m; ++i) {
      const double x = p[3 * i], y = p[3 * i + 1], z = p[3 * i + 2];
      const double rho = std::sqrt(x * x + y * y);  // floats: no overflow, hypot's care not needed
      // finite and not at the origin (NaN fails every compare)
      ok[i] = (rho <= std::numeric_limits<double>::max()) & (std::fabs(z) <= 3.5e38) &
              ((rho > 0.0) | (z != 0.0));
      el[i] = fast_atan2(z, rho) * kRadToDeg;
      const double a = fast_atan2(-y, x) * kRadToDeg;  // (-180, 180]
      az[i] = a + (a < 0.0 ? 360.0 : 0.0);
    }
    for (size_t i = 0; i < m; ++i) {
      if (!ok[i]) {
        ++invalid;
        continue;
      }
      pts.push_back({static_cast<int32_t>(b + i), el[i], az[i] >= 360.0 ? 0.0 : az[i]});
    }
  }
  return pts;
}

// A scan in laser order: each point's azimuth along the sweep (u, growing) and the number of
// wraps before it; none when the azimuth does not sweep steadily (shuffled, resampled).
struct Sweep {
  double sense = 1.0;          // +1: clockwise azimuth grows along the sweep
  std::vector<double> u;       // per point, in [0, 360)
  std::vector<int32_t> wraps;  // per point
};

std::optional<Sweep> laser_sweep(const std::vector<Polar>& pts) {
  const size_t n = pts.size();
  if (n < kMinOrderLasers * kMinLaserPoints) return std::nullopt;
  size_t small = 0, forward = 0;
  for (size_t i = 1; i < n; ++i) {
    const double d = pts[i].azimuth_deg - pts[i - 1].azimuth_deg;
    if (std::fabs(d) < 5.0) ++small, forward += d >= 0.0;
  }
  if (10 * small < 9 * (n - 1)) return std::nullopt;
  Sweep s;
  s.sense = 2 * forward >= small ? 1.0 : -1.0;
  s.u.resize(n);
  s.wraps.resize(n);
  int32_t wraps = 0;
  for (size_t i = 0; i < n; ++i) {
    s.u[i] = wrap360(s.sense * pts[i].azimuth_deg);
    if (i > 0 && s.u[i] - s.u[i - 1] < -180.0 && ++wraps > kMaxOrderWraps) return std::nullopt;
    s.wraps[i] = wraps;
  }
  if (wraps + 1 < kMinOrderLasers || n / static_cast<size_t>(wraps + 1) < kMinLaserPoints) {
    return std::nullopt;
  }
  return s;
}

// The laser of each point when every sweep starts at u_start: the wraps before it, less one
// while it has not yet come back to the start.
int32_t laser_at(const Sweep& s, size_t i, double u_start) {
  return std::max(0, s.wraps[i] - (s.u[i] < u_start ? 1 : 0));
}

// The spread of each trial start: the sum over lasers of their elevations' squared deviations.
// A point of `wraps` w is in laser w for the trials at or below its u and in laser max(0, w - 1)
// for those above, so with the points' sums binned by laser and by how many trials lie at or
// below them, each trial's per-laser sums are a suffix of its laser's bins plus a prefix of the
// next laser's: one pass over the points for all trials (a pass per trial was 0.2 s for a
// 64-beam scan, most of a 20-frame KITTI run's time).
std::vector<double> trial_spreads(const Sweep& s, const std::vector<Polar>& pts,
                                  const std::vector<double>& trials) {
  struct Sums {
    double n = 0, sum = 0, sq = 0;
    void add(const Sums& o) { n += o.n, sum += o.sum, sq += o.sq; }
  };
  const size_t lasers = static_cast<size_t>(s.wraps.back()) + 1, t = trials.size();
  std::vector<size_t> rank(t);
  std::iota(rank.begin(), rank.end(), size_t{0});
  std::stable_sort(rank.begin(), rank.end(),
                   [&](size_t a, size_t b) { return trials[a] < trials[b]; });
  std::vector<double> sorted(t);
  for (size_t m = 0; m < t; ++m) sorted[m] = trials[rank[m]];
  const size_t bins = t + 1;  // bin j: j trials at or below the point's u
  std::vector<Sums> bin(lasers * bins);
  for (size_t i = 0; i < pts.size(); ++i) {
    const size_t j = static_cast<size_t>(std::upper_bound(sorted.begin(), sorted.end(), s.u[i]) -
                                         sorted.begin());
    const double e = pts[i].elevation_deg;
    bin[static_cast<size_t>(s.wraps[i]) * bins + j].add({1.0, e, e * e});
  }
  // at sorted trial m, laser k holds its own bins j > m, laser k + 1's bins j <= m, and
  // (k = 0) its own bins j <= m (the points before the first start)
  std::vector<Sums> above(lasers * t), below(lasers * t);
  for (size_t k = 0; k < lasers; ++k) {
    Sums a, b;
    for (size_t m = t; m-- > 0;) above[k * t + m] = (a.add(bin[k * bins + m + 1]), a);
    for (size_t m = 0; m < t; ++m) below[k * t + m] = (b.add(bin[k * bins + m]), b);
  }
  std::vector<double> spread(t, 0.0);
  for (size_t m = 0; m < t; ++m) {
    double total = 0.0;
    for (size_t k = 0; k < lasers; ++k) {
      Sums c = above[k * t + m];
      if (k + 1 < lasers) c.add(below[(k + 1) * t + m]);
      if (k == 0) c.add(below[m]);
      if (c.n > 0.0) total += c.sq - c.sum * c.sum / c.n;
    }
    spread[rank[m]] = total;
  }
  return spread;
}

// Where the sweeps start (u), common to all lasers: the split that leaves each laser's
// elevations tightest (trial_spreads). The scan's first point is no answer: its laser may have no
// return at the start (a quarter of a 128-beam scan's lasers begin 11-13 deg late), and each
// point before it would go to the previous laser. 1 deg steps, then 0.05 deg around the best;
// the first of the trials with the least spread (the first trial: where the scan starts).
double sweep_start_u(const Sweep& s, const std::vector<Polar>& pts) {
  std::vector<double> trials{s.u.front()};
  for (int deg = 0; deg < 360; ++deg) trials.push_back(deg);
  std::vector<double> v = trial_spreads(s, pts, trials);
  double best = trials[0], best_spread = v[0];
  const auto pick = [&] {
    for (size_t i = 0; i < trials.size(); ++i)
      if (v[i] < best_spread) best = trials[i], best_spread = v[i];
  };
  pick();
  const double coarse = best;
  trials.clear();
  for (double d = -1.0; d <= 1.0; d += 0.05) trials.push_back(wrap360(coarse + d));
  v = trial_spreads(s, pts, trials);
  pick();
  return best;
}

std::vector<int32_t> lasers_of(const Sweep& s, double u_start) {
  std::vector<int32_t> laser(s.u.size());
  for (size_t i = 0; i < laser.size(); ++i) laser[i] = laser_at(s, i, u_start);
  return laser;
}

// Each laser's median elevation, and its row: the nearest of row_deg (empty: its own index).
// The median of every 4th point (a 64-beam laser still has ~500), a third of the frame's
// projection time otherwise.
LaserOrder laser_rows(const std::vector<Polar>& pts, const std::vector<int32_t>& laser,
                      const std::vector<double>& row_deg) {
  LaserOrder out;
  const int32_t lasers = *std::max_element(laser.begin(), laser.end()) + 1;
  std::vector<std::vector<double>> elevations(static_cast<size_t>(lasers));
  const size_t stride = pts.size() / static_cast<size_t>(lasers) >= 256 ? 4 : 1;  // 2^k
  for (size_t i = 0; i < pts.size(); ++i) {
    // every stride-th point, and each laser's first (a laser of a few points keeps a median)
    if ((i & (stride - 1)) == 0 || laser[i] != laser[i - 1]) {
      elevations[static_cast<size_t>(laser[i])].push_back(pts[i].elevation_deg);
    }
  }
  out.median_deg.assign(static_cast<size_t>(lasers), kNaN);
  std::vector<int32_t> row_of_laser(static_cast<size_t>(lasers), -1);
  for (size_t k = 0; k < elevations.size(); ++k) {
    auto& e = elevations[k];
    if (e.empty()) continue;
    const auto mid = e.begin() + static_cast<std::ptrdiff_t>(e.size() / 2);
    std::nth_element(e.begin(), mid, e.end());
    out.median_deg[k] = *mid;
    if (row_deg.empty()) {
      row_of_laser[k] = static_cast<int32_t>(k);
      continue;
    }
    double best = std::numeric_limits<double>::infinity();
    for (size_t r = 0; r < row_deg.size(); ++r) {
      const double d = std::fabs(row_deg[r] - *mid);
      if (d < best) best = d, row_of_laser[k] = static_cast<int32_t>(r);
    }
  }
  out.row.resize(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) out.row[i] = row_of_laser[static_cast<size_t>(laser[i])];
  return out;
}

}  // namespace

// Vertical angles from the elevation histogram (0.05 deg bins, smoothed with [1 2 1]):
//   1. candidates are local maxima; each gets its topographic prominence (height above the
//      higher of the two lowest points separating it from a higher bin), which ranks a ring's
//      own peak above the shoulders and noise around it;
//   2. rings > 0: the `rings` most prominent candidates at least 0.2 deg apart;
//      rings == 0: the same, over the clear peaks only: prominence >= half the height and at
//      least max(3, 1 % of the largest peak's) points within 0.1 deg;
//   3. each peak is refined to the mean elevation of the points within a quarter of the spacing
//      to its nearest neighbouring peak (0.5 deg for a lone peak).
std::vector<double> estimate_vertical_deg(const std::vector<double>& elevation_deg, int rings) {
  if (elevation_deg.empty() || rings < 0) return {};
  std::vector<double> sorted = elevation_deg;
  std::sort(sorted.begin(), sorted.end());
  const double origin = sorted.front() - 2 * kBinDeg;  // two empty bins each side
  const size_t bins = static_cast<size_t>((sorted.back() - sorted.front()) / kBinDeg) + 5;
  std::vector<double> hist(bins, 0.0), smooth(bins, 0.0);
  for (double e : sorted) {
    hist[std::min(bins - 1, static_cast<size_t>((e - origin) / kBinDeg))] += 1.0;
  }
  for (size_t k = 1; k + 1 < bins; ++k) smooth[k] = hist[k - 1] + 2 * hist[k] + hist[k + 1];

  struct Peak {
    size_t bin;
    double prominence, mass;
  };
  std::vector<Peak> peaks;
  std::vector<double> mass_prefix(bins + 1, 0.0);
  std::partial_sum(hist.begin(), hist.end(), mass_prefix.begin() + 1);
  double max_mass = 0.0;
  for (size_t k = 1; k + 1 < bins; ++k) {
    if (!(smooth[k] > smooth[k - 1] && smooth[k] >= smooth[k + 1])) continue;
    double left_min = smooth[k], right_min = smooth[k];
    for (size_t j = k; j-- > 0 && smooth[j] <= smooth[k];) left_min = std::min(left_min, smooth[j]);
    for (size_t j = k + 1; j < bins && smooth[j] <= smooth[k]; ++j) {
      right_min = std::min(right_min, smooth[j]);
    }
    const size_t a = k >= 2 ? k - 2 : 0, b = std::min(bins, k + 3);
    const double mass = mass_prefix[b] - mass_prefix[a];
    max_mass = std::max(max_mass, mass);
    peaks.push_back({k, smooth[k] - std::max(left_min, right_min), mass});
  }
  if (rings == 0) {
    const double min_mass = std::max(3.0, 0.01 * max_mass);
    peaks.erase(std::remove_if(peaks.begin(), peaks.end(),
                               [&](const Peak& p) {
                                 return p.prominence < 0.5 * smooth[p.bin] || p.mass < min_mass;
                               }),
                peaks.end());
  }
  std::stable_sort(peaks.begin(), peaks.end(),
                   [](const Peak& a, const Peak& b) { return a.prominence > b.prominence; });
  std::vector<size_t> chosen;
  for (const Peak& p : peaks) {
    if (rings > 0 && chosen.size() == static_cast<size_t>(rings)) break;
    const bool apart = std::all_of(chosen.begin(), chosen.end(), [&](size_t c) {
      return (c > p.bin ? c - p.bin : p.bin - c) >= static_cast<size_t>(kMinSeparationBins);
    });
    if (apart) chosen.push_back(p.bin);
  }
  std::sort(chosen.begin(), chosen.end());

  std::vector<double> prefix(sorted.size() + 1, 0.0);
  std::partial_sum(sorted.begin(), sorted.end(), prefix.begin() + 1);
  std::vector<double> angles;
  for (size_t i = 0; i < chosen.size(); ++i) {
    const auto centre = [&](size_t j) {
      return origin + (static_cast<double>(chosen[j]) + 0.5) * kBinDeg;
    };
    double spacing = std::numeric_limits<double>::infinity();
    if (i > 0) spacing = centre(i) - centre(i - 1);
    if (i + 1 < chosen.size()) spacing = std::min(spacing, centre(i + 1) - centre(i));
    const double window = std::isinf(spacing) ? 0.5 : 0.25 * spacing;
    const auto a = std::lower_bound(sorted.begin(), sorted.end(), centre(i) - window);
    const auto b = std::upper_bound(sorted.begin(), sorted.end(), centre(i) + window);
    const auto lo = static_cast<size_t>(a - sorted.begin());
    const auto hi = static_cast<size_t>(b - sorted.begin());
    // The window always holds the peak bin's points, so hi > lo.
    angles.push_back((prefix[hi] - prefix[lo]) / static_cast<double>(hi - lo));
  }
  return angles;
}

namespace {

// The arguments checked; the row angles to use (given rows keep the caller's order, angles to
// project onto must ascend).
std::vector<double> checked_angles(const float* xyz, size_t n,
                                   const std::vector<double>& vertical_deg, int rings, int columns,
                                   double split_deg, const PointPlacement& given) {
  if (rings < 0) throw Error("organize: rings must be >= 0, got " + std::to_string(rings));
  if (columns < 0 || columns > kMaxOrganizeColumns) {
    throw Error("organize: columns must be in [0, " + std::to_string(kMaxOrganizeColumns) +
                "], got " + std::to_string(columns));
  }
  if (!std::isfinite(split_deg)) throw Error("organize: split_deg must be finite");
  if (n > static_cast<size_t>(std::numeric_limits<int32_t>::max())) {
    throw Error("organize: at most 2^31 - 1 points, got " + std::to_string(n));
  }
  if (n > 0 && xyz == nullptr) throw Error("organize: null point buffer");
  check_grid(vertical_deg.size(), std::max(columns, 1));  // before anything grows with them
  if (given.ring != nullptr && vertical_deg.empty()) {
    throw Error("organize: a ring per point needs the rows' vertical angles");
  }
  if (given.column != nullptr && columns == 0) {
    throw Error("organize: a column per point needs the column count");
  }
  if (given.laser_order && (vertical_deg.empty() || given.ring != nullptr)) {
    throw Error(
        "organize: rows from the laser order need the rows' vertical angles, and no "
        "ring per point");
  }
  std::vector<double> angles = vertical_deg;
  const bool rows_given = given.ring != nullptr || given.laser_order;
  if (!rows_given) std::sort(angles.begin(), angles.end());
  for (size_t i = 0; i < angles.size(); ++i) {
    if (!std::isfinite(angles[i])) throw Error("organize: vertical angles must be finite");
    if (!rows_given && i > 0 && angles[i] == angles[i - 1]) {
      throw Error("organize: vertical angle " + std::to_string(angles[i]) + " deg given twice");
    }
  }
  return angles;
}

// Rows of the points from the laser order (PointPlacement::laser_order): res.laser_order and
// res.start_deg say what was found; every point -1 when the cloud is not in laser order.
std::vector<int32_t> laser_order_rows(const std::vector<Polar>& pts,
                                      const std::vector<double>& vertical_deg,
                                      const PointPlacement& given, OrganizeResult& res) {
  const std::optional<Sweep> sweep = laser_sweep(pts);
  res.laser_order = sweep.has_value();
  if (!sweep) return std::vector<int32_t>(pts.size(), -1);
  const double u_start = std::isnan(given.laser_start_deg)
                             ? sweep_start_u(*sweep, pts)
                             : wrap360(sweep->sense * given.laser_start_deg);
  res.start_deg = wrap360(sweep->sense * u_start);
  return laser_rows(pts, lasers_of(*sweep, u_start), vertical_deg).row;
}

// The row of every point (-1: dropped, counted in res.dropped); returns how many were placed.
int64_t assign_rows(const std::vector<Polar>& pts, const std::vector<int32_t>& order_rows,
                    int columns, const PointPlacement& given, OrganizeResult& res,
                    std::vector<int>& ring_of) {
  ring_of.resize(pts.size());
  int64_t placed = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (given.ring != nullptr || given.laser_order) {
      const int32_t r = given.laser_order ? order_rows[i] : given.ring[pts[i].index];
      ring_of[i] = r >= 0 && r < res.rings ? r : -1;
    } else {
      ring_of[i] = nearest_ring(res.vertical_deg, pts[i].elevation_deg);
    }
    if (given.column != nullptr &&
        (given.column[pts[i].index] < 0 || given.column[pts[i].index] >= columns)) {
      ring_of[i] = -1;
    }
    if (ring_of[i] < 0)
      ++res.dropped;
    else
      ++placed;
  }
  return placed;
}

// Columns estimated when not given (see the header): the firing step, widened while points
// collide, or the fewest columns under 1 % collisions.
int estimated_columns(const std::vector<Polar>& pts, const std::vector<int>& ring_of, int rings,
                      int64_t placed, double split_deg) {
  const int max_columns = max_columns_for(rings);
  const int at_step = columns_from_steps(pts, ring_of, rings);  // too many: an error after
  if (at_step == 0)
    return columns_for_collisions(pts, ring_of, rings, placed, split_deg, max_columns);
  if (at_step > max_columns) return at_step;
  return widen_for_collisions(pts, ring_of, rings, placed, split_deg, at_step, max_columns);
}

// Each point into its cell; of several, the one nearest the column centre (ties: the lower
// index); then the cells' coordinates copied. With PointPlacement::azimuth_period_ns, each cell's
// time from its point's azimuth: the clockwise share of the sweep from where it starts
// (res.start_deg; NaN: the first point), times the period.
void fill_cells(const float* xyz, const std::vector<Polar>& pts, const std::vector<int>& ring_of,
                double split_deg, const PointPlacement& given, OrganizeResult& res) {
  const size_t cells = static_cast<size_t>(res.rings) * static_cast<size_t>(res.columns);
  res.xyz_m.assign(3 * cells, std::numeric_limits<float>::quiet_NaN());
  res.valid.assign(cells, 0);
  res.source_index.assign(cells, -1);
  const bool stamped = given.azimuth_period_ns > 0;
  if (stamped) res.stamp_ns.assign(cells, 0);
  if (cells == 0) return;  // nothing was placed: no rings, or no usable point
  const double start = !std::isnan(res.start_deg) ? res.start_deg
                       : pts.empty()              ? 0.0
                                                  : pts.front().azimuth_deg;
  const double period = static_cast<double>(given.azimuth_period_ns);
  std::vector<double> off_centre(cells, 0.0);
  const ColumnGrid grid(split_deg, res.columns);
  for (size_t i = 0; i < pts.size(); ++i) {
    if (ring_of[i] < 0) continue;
    Placement p = grid.place(pts[i].azimuth_deg);
    if (given.column != nullptr) p = {given.column[pts[i].index], 0.0};  // ties: lower index
    const size_t cell = static_cast<size_t>(ring_of[i]) * static_cast<size_t>(res.columns) +
                        static_cast<size_t>(p.column);
    if (res.source_index[cell] >= 0) {
      ++res.collisions;
      // Strictly closer only: points arrive in input order, so ties keep the lower index.
      if (!(p.off_centre_deg < off_centre[cell])) continue;
    }
    res.source_index[cell] = pts[i].index;
    off_centre[cell] = p.off_centre_deg;
    if (stamped) {
      res.stamp_ns[cell] =
          given.azimuth_start_ns +
          static_cast<int64_t>(wrap360(pts[i].azimuth_deg - start) / 360.0 * period + 0.5);
    }
  }
  for (size_t cell = 0; cell < cells; ++cell) {
    const int32_t src = res.source_index[cell];
    if (src < 0) continue;
    res.valid[cell] = 1;
    std::copy_n(xyz + 3 * static_cast<size_t>(src), 3, res.xyz_m.data() + 3 * cell);
  }
}

}  // namespace

OrganizeResult organize(const float* xyz, size_t n, const std::vector<double>& vertical_deg,
                        int rings, int columns, double split_deg, const PointPlacement& given) {
  std::vector<double> angles =
      checked_angles(xyz, n, vertical_deg, rings, columns, split_deg, given);
  OrganizeResult res;
  const std::vector<Polar> pts = polar_points(xyz, n, res.invalid);
  res.dropped = res.invalid;
  const std::vector<int32_t> order_rows =
      given.laser_order ? laser_order_rows(pts, vertical_deg, given, res) : std::vector<int32_t>{};
  if (angles.empty()) {
    std::vector<double> elevation(pts.size());
    std::transform(pts.begin(), pts.end(), elevation.begin(),
                   [](const Polar& p) { return p.elevation_deg; });
    res.vertical_deg = estimate_vertical_deg(elevation, rings);
  } else {
    res.vertical_deg = std::move(angles);
  }
  res.rings = static_cast<int>(res.vertical_deg.size());
  std::vector<int> ring_of;
  const int64_t placed = assign_rows(pts, order_rows, columns, given, res, ring_of);
  res.columns = columns == 0 && placed > 0
                    ? estimated_columns(pts, ring_of, res.rings, placed, split_deg)
                    : columns;
  check_grid(static_cast<size_t>(res.rings), static_cast<size_t>(res.columns));
  fill_cells(xyz, pts, ring_of, split_deg, given, res);
  return res;
}

LaserOrder rows_from_laser_order(const float* xyz, size_t n, const std::vector<double>& row_deg) {
  int64_t invalid = 0;
  const std::vector<Polar> pts = polar_points(xyz, n, invalid);
  const std::optional<Sweep> sweep = laser_sweep(pts);
  if (!sweep) return {};
  const double u_start = sweep_start_u(*sweep, pts);
  LaserOrder by_point = laser_rows(pts, lasers_of(*sweep, u_start), row_deg);
  LaserOrder out{std::vector<int32_t>(n, -1), std::move(by_point.median_deg),
                 wrap360(sweep->sense * u_start)};
  for (size_t i = 0; i < pts.size(); ++i)
    out.row[static_cast<size_t>(pts[i].index)] = by_point.row[i];
  return out;
}

}  // namespace lidarnn
