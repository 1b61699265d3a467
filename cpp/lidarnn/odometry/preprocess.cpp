#include "lidarnn/odometry/preprocess.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "lidarnn/icp/transform.hpp"
#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/buffer.hpp"

namespace lidarnn::odometry {

namespace {
// The voxels seen so far, as an open-addressing set of keys (a std::unordered_set allocated a
// node per voxel: a third of the subsampling stage); keys use 63 bits, so all-ones marks an
// empty slot.
class VoxelSet {
 public:
  VoxelSet(size_t max_points, double voxel_m) : inv_(1.0 / voxel_m) {
    while (cap_ < 2 * max_points) cap_ *= 2;
    table_.assign(cap_, kEmpty);
    shift_ = 64 - __builtin_ctzll(cap_);
  }
  /// true if the voxel of (x, y, z) was not seen before (and marks it seen)
  bool insert(double x, double y, double z) {
    // 21 bits per axis: +-1e6 voxels, far beyond any sensor's range at a sensible voxel size
    uint64_t key = 0;
    for (const double v : {x, y, z}) {
      const int64_t c = static_cast<int64_t>(std::floor(v * inv_)) + (1 << 20);
      key = (key << 21) | (static_cast<uint64_t>(c) & 0x1FFFFF);
    }
    size_t h = static_cast<size_t>((key * 0x9E3779B97F4A7C15ull) >> shift_);
    while (table_[h] != kEmpty && table_[h] != key) h = (h + 1) & (cap_ - 1);
    if (table_[h] == key) return false;
    table_[h] = key;
    return true;
  }

 private:
  static constexpr uint64_t kEmpty = ~uint64_t{0};
  double inv_;
  size_t cap_ = 16;
  int shift_ = 0;
  nn::Buffer<uint64_t> table_;  // recycled: a fresh table every frame was page-faulted anew
};

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
}  // namespace

std::vector<double> voxel_subsample(const double* p, size_t n, double voxel_m) {
  std::vector<double> out;
  if (!(voxel_m > 0)) {
    out.assign(p, p + 3 * n);
    return out;
  }
  VoxelSet seen(n, voxel_m);
  out.reserve(3 * n);
  for (size_t i = 0; i < n; ++i)
    if (seen.insert(p[3 * i], p[3 * i + 1], p[3 * i + 2]))
      out.insert(out.end(), p + 3 * i, p + 3 * i + 3);
  return out;
}

std::vector<uint8_t> voxel_thin(const float* xyz_m, const uint8_t* valid, size_t cells,
                                double voxel_m) {
  std::vector<uint8_t> keep(valid, valid + cells);
  if (!(voxel_m > 0)) return keep;
  VoxelSet seen(cells, voxel_m);
  for (size_t c = 0; c < cells; ++c)
    if (keep[c]) {
      const float* p = xyz_m + 3 * c;
      keep[c] = nn::finite3(p) && seen.insert(p[0], p[1], p[2]);
    }
  return keep;
}
void organized_normals(const float* xyz_m, const uint8_t* valid, int rings, int columns,
                       float* normal, double max_gap_m, const uint8_t* cells, int threads) {
  const auto ok = [&](int r, int c) {
    return r >= 0 && r < rings && valid[size_t(r) * columns + c] != 0;
  };
  const auto at = [&](int r, int c) {
    const float* p = xyz_m + 3 * (size_t(r) * columns + c);
    return Eigen::Vector3d(p[0], p[1], p[2]);
  };
  // each cell's normal from its neighbours alone: rings split between the threads
  nn::parallel_for(size_t(std::max(rings, 0)), threads, [&](size_t ring_begin, size_t ring_end) {
    for (int r = int(ring_begin); r < int(ring_end); ++r) {
      for (int c = 0; c < columns; ++c) {
        float* n = normal + 3 * (size_t(r) * columns + c);
        n[0] = n[1] = n[2] = kNaN;
        if (!ok(r, c) || (cells != nullptr && !cells[size_t(r) * columns + c])) continue;
        const Eigen::Vector3d p = at(r, c);
        // neighbours may be farther apart at long range: allow a gap growing with the range
        const double gap = max_gap_m + 0.1 * p.norm();
        // one difference along the scan (columns wrap around) and one across rings, each to the
        // nearer neighbour: a central difference would straddle an edge (floor to wall); squared
        // lengths compared (a square root per neighbour was a third of this function)
        const auto diff = [&](int r0, int c0, int r1, int c1, Eigen::Vector3d& d) {
          double best = gap * gap;
          bool found = false;
          for (const auto& [rr, cc] : {std::pair{r0, c0}, std::pair{r1, c1}}) {
            if (!ok(rr, cc)) continue;
            const Eigen::Vector3d e = at(rr, cc) - p;
            if (e.squaredNorm() <= best) {  // the sign does not matter: the normal faces the sensor
              best = e.squaredNorm();
              d = e;
              found = true;
            }
          }
          return found;
        };
        Eigen::Vector3d du, dv;
        if (!diff(r, (c + columns - 1) % columns, r, (c + 1) % columns, du)) continue;
        if (!diff(r - 1, c, r + 1, c, dv)) continue;
        Eigen::Vector3d nn = du.cross(dv);
        const double len = nn.norm();
        if (!(len > 1e-12)) continue;
        nn /= len;
        if (nn.dot(p) > 0) nn = -nn;  // face the sensor
        n[0] = float(nn.x());
        n[1] = float(nn.y());
        n[2] = float(nn.z());
      }
    }
  });
}

const float* Preprocessor::deskew(const Frame& f, const FrameTime& t,
                                  const Eigen::Isometry3d& delta) {
  const size_t cells = f.cells();
  s_.resize(cells);
  deskewed_.resize(3 * cells);
  grid_.resize(3 * cells);
  // each cell moved alone: the same points for any split between the threads
  nn::parallel_for(cells, opt_.threads, [&](size_t begin, size_t end) {
    for (size_t c = begin; c < end; ++c) {
      const int64_t st = f.first.stamp_ns[c];
      s_[c] = st ? double(st - t.ref_ns) / t.interval_ns : 0.0;
    }
    icp::deskew(delta, s_.data() + begin, f.first.xyz_m.data() + 3 * begin, end - begin,
                deskewed_.data() + 3 * begin);
    std::copy(deskewed_.begin() + 3 * begin, deskewed_.begin() + 3 * end,
              grid_.begin() + 3 * begin);
  });
  return grid_.data();
}

const float* Preprocessor::deskew_grid(const float* xyz_m, const int32_t* dt_ns, size_t cells,
                                       const Eigen::Isometry3d& delta, double interval_ns,
                                       int64_t ref_offset_ns) {
  std::vector<double> s(cells);
  for (size_t c = 0; c < cells; ++c) s[c] = double(dt_ns[c] - ref_offset_ns) / interval_ns;
  std::vector<double> out(3 * cells);
  icp::deskew(delta, s.data(), xyz_m, cells, out.data());
  grid_.assign(out.begin(), out.end());
  return grid_.data();
}

const std::vector<double>& Preprocessor::query_points(const Frame& f, const float* xyz) {
  const size_t cells = f.cells();
  pts_.resize(3 * cells);
  size_t n = 0;
  const double min_r2 = opt_.min_range_m > 0 ? opt_.min_range_m * opt_.min_range_m : -1.0;
  const double max_r2 = opt_.max_range_m >= 0 ? opt_.max_range_m * opt_.max_range_m : -1.0;
  for (size_t c = 0; c < cells; ++c) {
    if (!f.first.valid[c]) continue;
    const float* p = xyz + 3 * c;
    if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2])) continue;
    const double x = p[0], y = p[1], z = p[2], r2 = x * x + y * y + z * z;
    if (r2 < min_r2 || r2 > max_r2) continue;  // the range gate, squared
    pts_[3 * n] = x;
    pts_[3 * n + 1] = y;
    pts_[3 * n + 2] = z;
    ++n;
  }
  query_ = voxel_subsample(pts_.data(), n, opt_.voxel_m);
  return query_;
}

}  // namespace lidarnn::odometry
