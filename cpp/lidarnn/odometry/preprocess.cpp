#include "lidarnn/odometry/preprocess.hpp"

#include <algorithm>
#if defined(__AVX2__)
#include <immintrin.h>
#endif
#include <cmath>
#include <limits>
#include <utility>

#include "lidarnn/error.hpp"
#include "lidarnn/icp/transform.hpp"
#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/buffer.hpp"
#include "lidarnn/nn/cells.hpp"

namespace lidarnn::odometry {

namespace {
// The voxels seen so far, as an open-addressing set of keys (a std::unordered_set allocated a
// node per voxel: a third of the subsampling stage); keys use 63 bits, so all-ones marks an
// empty slot. Sized by the voxels expected, doubling at half full: sized by the points (a 1 MiB
// table for a 57,600-cell grid, cleared every frame and missed in L1 at every probe) it cost a
// fifth of the subsample, whose 1 m voxels number a few hundred.
// Points farther than this many voxels from the sensor are no points (their voxel index would
// overflow int64; at any sensible voxel size they are billions of kilometres out).
constexpr double kMaxVoxels = 1e15;
double max_voxel_r2(double voxel_m) { return (kMaxVoxels * voxel_m) * (kMaxVoxels * voxel_m); }

// The voxel of (x, y, z) (inv: 1 / edge), in 63 bits: 21 an axis, +-1e6 voxels, far beyond any
// sensor's range at a sensible voxel size (the callers keep points within kMaxVoxels of the
// origin: the conversion cannot overflow).
uint64_t voxel_key(double inv, double x, double y, double z) {
  uint64_t key = 0;
  for (const double v : {x, y, z}) {
    const int64_t c = static_cast<int64_t>(std::floor(v * inv));
    key = (key << 21) | (static_cast<uint64_t>(c + (1 << 20)) & 0x1FFFFF);
  }
  return key;
}

class VoxelSet {
 public:
  VoxelSet(double voxel_m, size_t expected) : inv_(1.0 / voxel_m) {
    while (cap() < 2 * expected) ++log2_cap_;
    table_.assign(cap(), kEmpty);
  }
  /// true if the voxel of (x, y, z) was not seen before (and marks it seen)
  bool insert(double x, double y, double z) { return insert(key_of(x, y, z)); }
  uint64_t key_of(double x, double y, double z) const { return voxel_key(inv_, x, y, z); }
  /// key_of for the points of m listed cells (four at a time with AVX2, the same keys)
  void keys_of(const float* xyz, const uint32_t* cells, size_t m, uint64_t* key) const {
    size_t i = 0;
#if defined(__AVX2__)
    const __m256d inv = _mm256_set1_pd(inv_), lim = _mm256_set1_pd(2147483647.0);
    const __m256i bias = _mm256_set1_epi64x(int64_t{1} << 20), mask = _mm256_set1_epi64x(0x1FFFFF);
    for (; i + 4 <= m; i += 4) {
      const float* p[4] = {xyz + 3 * size_t(cells[i]), xyz + 3 * size_t(cells[i + 1]),
                           xyz + 3 * size_t(cells[i + 2]), xyz + 3 * size_t(cells[i + 3])};
      __m256i k = _mm256_setzero_si256();
      bool in_range = true;
      for (int a = 0; a < 3; ++a) {
        const __m256d v =
            _mm256_floor_pd(_mm256_mul_pd(_mm256_setr_pd(p[0][a], p[1][a], p[2][a], p[3][a]), inv));
        // the int32 conversion is exact within its range; beyond it, key_of's int64 one
        const __m256d big =
            _mm256_cmp_pd(_mm256_andnot_pd(_mm256_set1_pd(-0.0), v), lim, _CMP_NLE_UQ);  // or NaN
        in_range &= _mm256_movemask_pd(big) == 0;
        const __m256i c = _mm256_cvtepi32_epi64(_mm256_cvtpd_epi32(v));
        k = _mm256_or_si256(_mm256_slli_epi64(k, 21),
                            _mm256_and_si256(_mm256_add_epi64(c, bias), mask));
      }
      if (in_range) {
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(key + i), k);
      } else {
        for (int j = 0; j < 4; ++j) key[i + j] = key_of(p[j][0], p[j][1], p[j][2]);
      }
    }
#endif
    for (; i < m; ++i) {
      const float* p = xyz + 3 * size_t(cells[i]);
      key[i] = key_of(p[0], p[1], p[2]);
    }
  }
  bool insert(uint64_t key) {
    const size_t h = find(key);
    if (table_[h] == key) return false;
    table_[h] = key;
    if (__builtin_expect(2 * ++size_ > cap(), 0)) grow();
    return true;
  }
  /// The key's slot, and whether it was placed there now. Never grows (so slots stay where they
  /// are): the set must be sized for every key placed.
  std::pair<size_t, bool> place(uint64_t key) {
    const size_t h = find(key);
    if (table_[h] == key) return {h, false};
    if (2 * (size_ + 1) > cap()) throw Error("VoxelSet::place: more keys than it was sized for");
    table_[h] = key;
    ++size_;
    return {h, true};
  }
  size_t capacity() const { return cap(); }
  /// Keeps, of the cells listed (xyz: 3 floats per cell), those whose point is the first seen
  /// of its voxel, in order, compacting `cells`; returns how many. A point in its predecessor's
  /// voxel is not the first of it, so only where the voxel changes is the set asked: a ring
  /// stays in a 1 m voxel for tens of points (keys, changes and their list without a branch).
  size_t keep_first(const float* xyz, uint32_t* cells, size_t n) {
    constexpr size_t kBlock = 256;
    uint64_t key[kBlock];
    uint8_t changed[kBlock];
    uint32_t at[kBlock + nn::kUsableSlack];
    uint64_t prev = kEmpty;  // no key
    size_t kept = 0;
    for (size_t b = 0; b < n; b += kBlock) {
      const size_t m = std::min(kBlock, n - b);
      keys_of(xyz, cells + b, m, key);
      changed[0] = key[0] != prev;
      for (size_t i = 1; i < m; ++i) changed[i] = key[i] != key[i - 1];
      prev = key[m - 1];
      const size_t k = nn::marked_indices(changed, m, 0, at);
      // written at or before the entry read: the list is compacted in place
      for (size_t j = 0; j < k; ++j)
        if (insert(key[at[j]])) cells[kept++] = cells[b + at[j]];
    }
    return kept;
  }

 private:
  static constexpr uint64_t kEmpty = ~uint64_t{0};
  size_t cap() const { return size_t{1} << log2_cap_; }
  size_t find(uint64_t key) const {  // the key's slot, or the empty slot where it would go
    size_t h = slot_of(key);
    while (table_[h] != kEmpty && table_[h] != key) h = (h + 1) & (cap() - 1);
    return h;
  }
  size_t slot_of(uint64_t key) const {
    return static_cast<size_t>((key * 0x9E3779B97F4A7C15ull) >> (64 - log2_cap_));
  }
  [[gnu::noinline]] void grow() {
    nn::Buffer<uint64_t> old(2 * cap(), kEmpty);
    old.swap(table_);
    ++log2_cap_;
    for (const uint64_t key : old) {
      if (key == kEmpty) continue;
      size_t h = slot_of(key);
      while (table_[h] != kEmpty) h = (h + 1) & (cap() - 1);
      table_[h] = key;
    }
  }
  double inv_;
  size_t size_ = 0;
  int log2_cap_ = 6;  // a table of 2^log2_cap_ slots
  nn::Buffer<uint64_t> table_;
};

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

}  // namespace

std::vector<double> voxel_subsample(const double* p, size_t n, double voxel_m) {
  std::vector<double> out;
  if (!(voxel_m > 0)) {
    out.assign(p, p + 3 * n);
    return out;
  }
  VoxelSet seen(voxel_m, n / 4);
  out.reserve(3 * n);
  const double max_r2 = max_voxel_r2(voxel_m);
  for (size_t i = 0; i < n; ++i) {
    const double* q = p + 3 * i;
    const double r2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];  // NaN or inf: not a point
    if (r2 <= max_r2 && seen.insert(q[0], q[1], q[2])) out.insert(out.end(), q, q + 3);
  }
  return out;
}

namespace {
// The usable cells inside [min_r2, max_r2], the first in scan order of each voxel (voxel_m 0:
// every one), into out (room for cells + kUsableSlack); their number returned. `expected`
// (0: a quarter of the usable cells) sizes the voxel set.
size_t first_of_voxels(const float* xyz, const uint8_t* valid, size_t cells, uint32_t* out,
                       double min_r2, double max_r2, double voxel_m, size_t expected) {
  if (!(voxel_m > 0)) return nn::usable_cells(xyz, valid, cells, out, min_r2, max_r2);
  const size_t n =
      nn::usable_cells(xyz, valid, cells, out, min_r2, std::min(max_r2, max_voxel_r2(voxel_m)));
  VoxelSet seen(voxel_m, expected > 0 ? expected : n / 4);
  return seen.keep_first(xyz, out, n);
}
}  // namespace

std::vector<uint32_t> voxel_thin_cells(const float* xyz_m, const uint8_t* valid, size_t cells,
                                       double voxel_m) {
  std::vector<uint32_t> kept(cells + nn::kUsableSlack);
  // a 0.2 m thinning keeps about one valid cell in five: the voxel set sized for a quarter
  kept.resize(first_of_voxels(xyz_m, valid, cells, kept.data(), -1.0, HUGE_VAL, voxel_m, 0));
  return kept;
}

std::vector<uint8_t> voxel_thin(const float* xyz_m, const uint8_t* valid, size_t cells,
                                double voxel_m) {
  if (!(voxel_m > 0)) return std::vector<uint8_t>(valid, valid + cells);
  std::vector<uint8_t> keep(cells, 0);
  for (const uint32_t c : voxel_thin_cells(xyz_m, valid, cells, voxel_m)) keep[c] = 1;
  return keep;
}

BaseVoxels base_voxels(const float* xyz_m, std::vector<uint32_t> thinned,
                       const Eigen::Isometry3d& T_world_sensor, double voxel_m) {
  BaseVoxels out;
  out.cells = std::move(thinned);
  out.keys.assign(out.cells.size(), BaseVoxels::kNoVoxel);
  if (!(voxel_m > 0)) return out;
  const double inv = 1.0 / voxel_m;
  const Eigen::Matrix3d R = T_world_sensor.linear();
  const Eigen::Vector3d t = T_world_sensor.translation();
  const double max_r2 = max_voxel_r2(voxel_m);
  for (size_t i = 0; i < out.cells.size(); ++i) {
    const float* p = xyz_m + 3 * size_t(out.cells[i]);
    const Eigen::Vector3d w = R * Eigen::Vector3d(p[0], p[1], p[2]) + t;
    out.keys[i] =
        w.squaredNorm() <= max_r2 ? voxel_key(inv, w.x(), w.y(), w.z()) : BaseVoxels::kNoVoxel;
  }
  return out;
}

namespace {
// The world voxels claimed so far and the base that claimed each: one probe a key, and a base's
// own points in one voxel (its thinning is in its sensor frame's voxels) all stay.
class Claims {
 public:
  explicit Claims(size_t expected) {
    while (cap() < 2 * expected) ++log2_cap_;
    key_.assign(cap(), kEmpty);
    owner_.assign(cap(), 0);
  }
  /// Base b may search a point in this voxel: no earlier base claimed it (now b has), or b did.
  bool claim(uint64_t key, uint16_t b) {
    size_t h = static_cast<size_t>((key * 0x9E3779B97F4A7C15ull) >> (64 - log2_cap_));
    while (key_[h] != kEmpty && key_[h] != key) h = (h + 1) & (cap() - 1);
    if (key_[h] == key) return owner_[h] == b;
    key_[h] = key;  // sized for every key: never over half full
    owner_[h] = b;
    return true;
  }

 private:
  static constexpr uint64_t kEmpty = BaseVoxels::kNoVoxel;  // keys use 63 bits
  size_t cap() const { return size_t{1} << log2_cap_; }
  int log2_cap_ = 6;
  nn::Buffer<uint64_t> key_;
  nn::Buffer<uint16_t> owner_;
};
}  // namespace

void thin_together(const std::vector<const BaseVoxels*>& bases,
                   const std::vector<uint8_t*>& searched, size_t cells) {
  if (bases.size() > 65535) throw Error("thin_together: at most 65,535 bases");
  size_t expected = 0;
  for (const BaseVoxels* b : bases) expected += b->keys.size();
  Claims claims(expected);
  for (size_t b = 0; b < bases.size(); ++b) {
    const BaseVoxels& v = *bases[b];
    std::fill(searched[b], searched[b] + cells, uint8_t{0});
    // tested against the earlier bases only: a base's own thinning stands as it is
    for (size_t i = 0; i < v.keys.size(); ++i)
      searched[b][v.cells[i]] =
          v.keys[i] == BaseVoxels::kNoVoxel || claims.claim(v.keys[i], uint16_t(b));
  }
}

namespace {
// The normal of cell (r, c) from its grid neighbours, written to n (left as it is if none).
void cell_normal(const float* xyz_m, const uint8_t* valid, int rings, int columns, double max_gap_m,
                 int r, int c, float* n) {
  const auto ok = [&](int rr, int cc) {
    return rr >= 0 && rr < rings && valid[size_t(rr) * columns + cc] != 0;
  };
  const auto at = [&](int rr, int cc) {
    const float* q = xyz_m + 3 * (size_t(rr) * columns + cc);
    return Eigen::Vector3d(q[0], q[1], q[2]);
  };
  if (!ok(r, c)) return;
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
  if (!diff(r, (c + columns - 1) % columns, r, (c + 1) % columns, du)) return;
  if (!diff(r - 1, c, r + 1, c, dv)) return;
  Eigen::Vector3d nn = du.cross(dv);
  const double len = nn.norm();
  if (!(len > 1e-12)) return;
  nn /= len;
  if (nn.dot(p) > 0) nn = -nn;  // face the sensor
  n[0] = float(nn.x());
  n[1] = float(nn.y());
  n[2] = float(nn.z());
}
}  // namespace

void organized_normals(const float* xyz_m, const uint8_t* valid, int rings, int columns,
                       float* normal, double max_gap_m, const uint8_t* cells, int threads) {
  const size_t n_cells = size_t(std::max(rings, 0)) * size_t(std::max(columns, 0));
  // the cells wanted, as a list: a base keeps one cell in five, in no pattern a branch
  // predicts (a valid cell with a non-finite point has no normal either way)
  nn::Buffer<uint32_t> wanted(n_cells + nn::kUsableSlack);
  const size_t n =
      nn::usable_cells(xyz_m, cells != nullptr ? cells : valid, n_cells, wanted.data());
  organized_normals(xyz_m, valid, rings, columns, normal, max_gap_m, wanted.data(), n, threads);
}

void organized_normals(const float* xyz_m, const uint8_t* valid, int rings, int columns,
                       float* normal, double max_gap_m, const uint32_t* wanted, size_t n_wanted,
                       int threads) {
  const size_t n_cells = size_t(std::max(rings, 0)) * size_t(std::max(columns, 0));
  std::fill(normal, normal + 3 * n_cells, kNaN);
  // each cell's normal from its neighbours alone: the cells split between the threads
  nn::parallel_for(n_wanted, threads, [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const int r = int(wanted[i] / uint32_t(columns)), c = int(wanted[i] % uint32_t(columns));
      cell_normal(xyz_m, valid, rings, columns, max_gap_m, r, c, normal + 3 * size_t(wanted[i]));
    }
  });
}

const float* Preprocessor::deskew(const FrameView& f, const FrameTime& t,
                                  const Eigen::Isometry3d& delta) {
  const size_t cells = f.cells();
  s_.resize(cells);
  deskewed_.resize(3 * cells);
  grid_.resize(3 * cells);
  // each cell moved alone: the same points for any split between the threads
  nn::parallel_for(cells, opt_.threads, [&](size_t begin, size_t end) {
    for (size_t c = begin; c < end; ++c) {
      const int64_t st = f.cell_stamp_ns[c];
      s_[c] = st ? double(st - t.ref_ns) / t.interval_ns : 0.0;
    }
    icp::deskew(delta, s_.data() + begin, f.xyz_m + 3 * begin, end - begin,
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

const std::vector<double>& Preprocessor::query_points(const FrameView& f, const float* xyz) {
  cells_.resize(f.cells() + nn::kUsableSlack);
  // the range gate, squared
  const size_t kept =
      first_of_voxels(xyz, f.valid, f.cells(), cells_.data(), opt_.min_range_m * opt_.min_range_m,
                      opt_.max_range_m * opt_.max_range_m, opt_.voxel_m, expected_voxels_);
  query_.resize(3 * kept);
  for (size_t i = 0; i < kept; ++i) {
    const float* p = xyz + 3 * size_t(cells_[i]);
    for (int k = 0; k < 3; ++k) query_[3 * i + k] = p[k];
  }
  // the next frame has about as many voxels: room for four times as many, a table an eighth
  // full, where a probe rarely meets another key
  expected_voxels_ = 4 * std::max<size_t>(kept, 64);
  return query_;
}

}  // namespace lidarnn::odometry
