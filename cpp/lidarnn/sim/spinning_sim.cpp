#include "lidarnn/sim/spinning_sim.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <thread>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/sensors/velodyne/velodyne.hpp"
#include "lidarnn/sim/scene.hpp"
#include "lidarnn/sim/trajectory.hpp"

namespace lidarnn::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr int kMaxLasers = 1024;
constexpr int kMaxColumns = 100000;
constexpr int64_t kMaxRaysPerFrame = int64_t{1} << 23;
constexpr int kMaxThreads = 1024;

[[noreturn]] void fail(const std::string& what) { throw Error("spinning simulator: " + what); }

// HDL-64E: within each block of 32 lasers (ids 0-31 upper, 32-63 lower), the elevation rank of
// laser id i, 0 = the block's highest beam. Read off a factory calibration (ros-drivers/velodyne
// velodyne_pointcloud/params/64e_utexas.yaml); both blocks follow the same pattern.
constexpr int kHdl64BlockRank[32] = {27, 26, 5,  4,  25, 24, 31, 30, 23, 22, 29, 28, 15, 14, 21, 20,
                                     13, 12, 19, 18, 11, 10, 17, 16, 3,  2,  9,  8,  1,  0,  7,  6};

SpinningBeams velodyne_preset(const char* name, const VelodyneModel& m, int columns) {
  SpinningBeams b;
  b.name = name;
  b.vertical_deg.assign(m.vertical_deg, m.vertical_deg + m.channels);
  for (int l = 0; l < m.channels; ++l) b.firing_offset_ns.push_back(l * m.laser_ns);
  b.columns = columns;
  return b;
}

// Nominal HDL-64E: upper block +2 .. -8.33 deg (1/3 deg apart), lower block -8.83 .. -24.9 deg;
// laser i of each block fires with laser i of the other, 1.5 us after laser i - 1.
SpinningBeams hdl64_preset() {
  SpinningBeams b;
  b.name = "hdl64";
  for (int l = 0; l < 64; ++l) {
    const int rank = kHdl64BlockRank[l % 32];
    b.vertical_deg.push_back(l < 32 ? 2.0 - rank / 3.0 : -8.83 - rank * (24.9 - 8.83) / 31.0);
    b.firing_offset_ns.push_back((l % 32) * 1500);
  }
  b.columns = 2000;
  return b;
}

// Ouster-like: 128 beams uniform over +-22.5 deg, channel 0 the highest, all fired at once.
SpinningBeams os128_preset() {
  SpinningBeams b;
  b.name = "os128";
  for (int l = 0; l < 128; ++l) b.vertical_deg.push_back(22.5 - 45.0 * l / 127.0);
  b.firing_offset_ns.assign(128, 0);
  b.columns = 2048;
  return b;
}

SpinningBeams preset(const std::string& name) {
  if (name == "vlp16") return velodyne_preset("vlp16", kVlp16Model, 1800);
  if (name == "hdl32") return velodyne_preset("hdl32", kHdl32eModel, 2170);
  if (name == "hdl64") return hdl64_preset();
  if (name == "os128") return os128_preset();
  fail("unknown beams '" + name + "' (known: vlp16, hdl32, hdl64, os128, custom)");
}

double column_ns(double rpm, int columns) { return 60e9 / rpm / columns; }

void check_table(const SpinningBeams& b, double rpm) {
  const size_t n = b.vertical_deg.size();
  if (n < 1 || n > static_cast<size_t>(kMaxLasers))
    fail("vertical_deg needs 1.." + std::to_string(kMaxLasers) + " angles, got " +
         std::to_string(n));
  for (size_t l = 0; l < n; ++l)
    if (!(std::abs(b.vertical_deg[l]) < 90))
      fail("vertical_deg[" + std::to_string(l) + "] = " + std::to_string(b.vertical_deg[l]) +
           " is not in (-90, 90)");
  if (b.firing_offset_ns.size() != n)
    fail("firing_offset_ns needs one offset per laser (" + std::to_string(n) + "), got " +
         std::to_string(b.firing_offset_ns.size()));
  if (b.columns < 1 || b.columns > kMaxColumns)
    fail("columns must be in 1.." + std::to_string(kMaxColumns) + ", got " +
         std::to_string(b.columns));
  if (static_cast<int64_t>(n) * b.columns > kMaxRaysPerFrame)
    fail("lasers x columns = " + std::to_string(n * b.columns) + " exceeds " +
         std::to_string(kMaxRaysPerFrame) + " rays per frame");
  // A firing after its column's end would belong to the next column.
  const double col_ns = column_ns(rpm, b.columns);
  for (size_t l = 0; l < n; ++l)
    if (b.firing_offset_ns[l] < 0 || static_cast<double>(b.firing_offset_ns[l]) >= col_ns)
      fail("firing_offset_ns[" + std::to_string(l) +
           "] = " + std::to_string(b.firing_offset_ns[l]) + " is not in [0, column period " +
           std::to_string(col_ns) + " ns)");
}

void check_options(const SpinningSimOptions& o) {
  if (!(o.rpm >= 60 && o.rpm <= 3600)) fail("rpm must be in 60..3600");
  if (o.frames < 1) fail("frames must be >= 1");
  if (o.first_frame < 0) fail("first_frame must be >= 0");
  const double end_ns = static_cast<double>(o.start_ns) +
                        (static_cast<double>(o.first_frame) + o.frames + 1) * 60e9 / o.rpm;
  if (!(end_ns < 9.2e18) || !(static_cast<double>(o.start_ns) > -9.2e18))
    fail("start_ns + the frames' duration overflows int64 nanoseconds");
  if (!std::isfinite(o.speed_mps) || !std::isfinite(o.yaw_rate_dps))
    fail("speed_mps and yaw_rate_dps must be finite");
  if (!(o.wobble_deg >= 0 && o.wobble_deg <= 30)) fail("wobble_deg must be in 0..30");
  if (!(o.noise_m >= 0 && std::isfinite(o.noise_m))) fail("noise_m must be finite and >= 0");
  if (!(o.min_range_m >= 0 && o.max_range_m > o.min_range_m && o.max_range_m <= 10000))
    fail("bad range gate (need 0 <= min_range_m < max_range_m <= 10000)");
  if (o.order != "firing" && o.order != "laser" && o.order != "elevation")
    fail("order must be 'firing', 'laser' or 'elevation', got '" + o.order + "'");
  if (o.threads < 0 || o.threads > kMaxThreads)
    fail("threads must be in 0.." + std::to_string(kMaxThreads));
}

// Counter-based Gaussian: the noise of a ray depends on (seed, ray) only, so it is the same for
// any thread count and for a drive simulated in pieces (first_frame).
uint64_t splitmix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

double ray_gauss(uint32_t seed, uint64_t ray) {
  const uint64_t h1 = splitmix(ray ^ (static_cast<uint64_t>(seed) << 32));
  const uint64_t h2 = splitmix(h1);
  const double u1 = (static_cast<double>(h1 >> 11) + 1.0) * 0x1.0p-53;  // (0, 1]: log finite
  const double u2 = static_cast<double>(h2 >> 11) * 0x1.0p-53;
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

// One cast of the dense (columns x lasers) grid of a frame.
struct RayResult {
  float xyz[3];
  uint8_t intensity;
  bool hit;
};

// Everything a frame's rays need, shared read-only by the threads.
class Caster {
 public:
  Caster(const SpinningSimOptions& o, const SpinningBeams& b)
      : o_(o),
        b_(b),
        scene_(Scene::make(o.scene, o.seed)),
        traj_(spinning_trajectory(o)),
        rev_ns_(60e9 / o.rpm),
        lasers_(static_cast<int>(b.vertical_deg.size())) {
    // The motor passes the back (180 deg) in the middle of the idle time between a frame's last
    // firing and the next frame's first, so every laser's sweep lies strictly between two passes.
    const double last_ns = static_cast<double>(
        *std::max_element(b.firing_offset_ns.begin(), b.firing_offset_ns.end()));
    phase_rev_ = 0.5 * (1.0 - last_ns / column_ns(o.rpm, b.columns)) / b.columns;
    for (double w : b.vertical_deg) {
      cos_w_.push_back(std::cos(w * kDeg));
      sin_w_.push_back(std::sin(w * kDeg));
    }
    firing_sequence_.resize(lasers_);
    std::iota(firing_sequence_.begin(), firing_sequence_.end(), 0);
    std::stable_sort(firing_sequence_.begin(), firing_sequence_.end(),
                     [&](int a, int c) { return b.firing_offset_ns[a] < b.firing_offset_ns[c]; });
  }

  int lasers() const { return lasers_; }
  const std::vector<int>& firing_sequence() const { return firing_sequence_; }

  int64_t column_start_ns(int64_t frame, int column) const {
    const double k = static_cast<double>(frame) * b_.columns + column;
    return o_.start_ns + std::llround(k * rev_ns_ / b_.columns);
  }

  Eigen::Isometry3d pose_at(int64_t t_ns) const {
    return traj_.T_world_sensor(static_cast<double>(t_ns - o_.start_ns) * 1e-9);
  }

  // Motor azimuth (clockwise, radians) at t_ns; 180 deg just before each frame's first column.
  double azimuth_rad(int64_t t_ns) const {
    const double rev = static_cast<double>(t_ns - o_.start_ns) / rev_ns_ + phase_rev_;
    return 2.0 * M_PI * (rev - std::floor(rev)) + M_PI;
  }

  // Casts every laser of one column; out holds `lasers` results in laser order.
  void cast_column(int64_t frame, int column, RayResult* out) const {
    const int64_t t_col = column_start_ns(frame, column);
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    int64_t t_pose = std::numeric_limits<int64_t>::min();
    for (int l : firing_sequence_) {
      RayResult& r = out[l];
      r.hit = false;
      const int64_t t = t_col + b_.firing_offset_ns[l];
      if (t != t_pose) {  // lasers fired together share one pose
        T = pose_at(t);
        t_pose = t;
      }
      const double a = azimuth_rad(t);
      const Eigen::Vector3d dir_s(cos_w_[l] * std::cos(a), -cos_w_[l] * std::sin(a), sin_w_[l]);
      const Hit h = scene_.raycast(T.translation(), T.linear() * dir_s, o_.max_range_m);
      if (h.count == 0) continue;
      const Echo& e = h.strongest();
      const uint64_t ray =
          (static_cast<uint64_t>(frame) * b_.columns + column) * lasers_ + static_cast<uint64_t>(l);
      const double noise_m = o_.noise_m > 0 ? o_.noise_m * ray_gauss(o_.seed, ray) : 0.0;
      const double range_m = e.range_m + noise_m;
      if (!(range_m >= o_.min_range_m && range_m <= o_.max_range_m)) continue;
      for (int k = 0; k < 3; ++k) r.xyz[k] = static_cast<float>(range_m * dir_s[k]);
      r.intensity = e.intensity;
      r.hit = true;
    }
  }

 private:
  const SpinningSimOptions& o_;
  const SpinningBeams& b_;
  const Scene scene_;
  const Trajectory traj_;
  const double rev_ns_;
  const int lasers_;
  double phase_rev_ = 0;  // motor angle past 180 deg at each frame's first column, revolutions
  std::vector<double> cos_w_, sin_w_;
  std::vector<int> firing_sequence_;  // lasers by firing offset (ties: by id)
};

// The (column, laser) visiting order of a frame's points: firing = column-major in firing order,
// laser / elevation = laser-major (ids ascending / highest beam first), columns ascending.
void append_points(const Caster& caster, const SpinningBeams& b, const std::string& order,
                   int64_t frame, const std::vector<RayResult>& grid, SpinningFrame& f) {
  const int L = caster.lasers(), C = b.columns;
  size_t hits = 0;
  for (const RayResult& r : grid) hits += r.hit;
  f.xyz_m.reserve(3 * hits);
  f.intensity.reserve(hits);
  f.ring.reserve(hits);
  f.laser.reserve(hits);
  f.column.reserve(hits);
  f.stamp_ns.reserve(hits);
  std::vector<int64_t> t_col(C);
  for (int c = 0; c < C; ++c) t_col[c] = caster.column_start_ns(frame, c);
  auto emit = [&](int c, int l) {
    const RayResult& r = grid[static_cast<size_t>(c) * L + l];
    if (!r.hit) return;
    f.xyz_m.insert(f.xyz_m.end(), r.xyz, r.xyz + 3);
    f.intensity.push_back(r.intensity);
    f.ring.push_back(b.ring[l]);
    f.laser.push_back(static_cast<uint16_t>(l));
    f.column.push_back(static_cast<uint32_t>(c));
    f.stamp_ns.push_back(t_col[c] + b.firing_offset_ns[l]);
  };
  if (order == "firing") {
    for (int c = 0; c < C; ++c)
      for (int l : caster.firing_sequence()) emit(c, l);
    return;
  }
  std::vector<int> lasers(L);
  std::iota(lasers.begin(), lasers.end(), 0);
  if (order == "elevation")
    std::stable_sort(lasers.begin(), lasers.end(),
                     [&](int a, int c) { return b.ring[a] > b.ring[c]; });
  for (int l : lasers)
    for (int c = 0; c < C; ++c) emit(c, l);
}

SpinningFrame simulate_frame(const Caster& caster, const SpinningSimOptions& o,
                             const SpinningBeams& b, int64_t frame, int threads,
                             std::vector<RayResult>& grid) {
  const int L = caster.lasers();
  nn::parallel_for(static_cast<size_t>(b.columns), threads, [&](size_t begin, size_t end) {
    for (size_t c = begin; c < end; ++c)
      caster.cast_column(frame, static_cast<int>(c), &grid[c * L]);
  });
  SpinningFrame f;
  const auto [lo, hi] = std::minmax_element(b.firing_offset_ns.begin(), b.firing_offset_ns.end());
  f.start_ns = caster.column_start_ns(frame, 0) + *lo;
  f.end_ns = caster.column_start_ns(frame, b.columns - 1) + *hi;
  f.T_world_sensor_start = caster.pose_at(f.start_ns);
  f.T_world_sensor_end = caster.pose_at(f.end_ns);
  append_points(caster, b, o.order, frame, grid, f);
  return f;
}

}  // namespace

SpinningBeams spinning_beams(const SpinningSimOptions& o) {
  if (!(o.rpm >= 60 && o.rpm <= 3600)) fail("rpm must be in 60..3600");
  SpinningBeams b;
  if (o.beams == "custom") {
    if (o.vertical_deg.empty()) fail("beams 'custom' needs vertical_deg");
    b.name = "custom";
    b.columns = 2048;
    b.firing_offset_ns.assign(o.vertical_deg.size(), 0);
  } else {
    b = preset(o.beams);
  }
  if (!o.vertical_deg.empty()) b.vertical_deg = o.vertical_deg;
  if (!o.firing_offset_ns.empty()) b.firing_offset_ns = o.firing_offset_ns;
  if (o.columns != 0) b.columns = o.columns;
  check_table(b, o.rpm);
  // Elevation rank, ties by laser id.
  std::vector<int> by_elevation(b.vertical_deg.size());
  std::iota(by_elevation.begin(), by_elevation.end(), 0);
  std::stable_sort(by_elevation.begin(), by_elevation.end(),
                   [&](int a, int c) { return b.vertical_deg[a] < b.vertical_deg[c]; });
  b.ring.resize(by_elevation.size());
  for (size_t r = 0; r < by_elevation.size(); ++r)
    b.ring[by_elevation[r]] = static_cast<uint16_t>(r);
  return b;
}

Trajectory spinning_trajectory(const SpinningSimOptions& o) {
  return drive_trajectory(o.speed_mps, o.yaw_rate_dps, o.wobble_deg);
}

SpinningOutput simulate_spinning(const SpinningSimOptions& o) {
  check_options(o);
  SpinningOutput out;
  out.beams = spinning_beams(o);
  const Caster caster(o, out.beams);
  const int threads = o.threads > 0
                          ? o.threads
                          : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<RayResult> grid(static_cast<size_t>(out.beams.columns) * caster.lasers());
  out.frames.reserve(o.frames);
  for (int k = 0; k < o.frames; ++k)
    out.frames.push_back(simulate_frame(caster, o, out.beams, o.first_frame + k, threads, grid));
  return out;
}

}  // namespace lidarnn::sim
