#include "lidarnn/nn/cells.hpp"

#include <algorithm>

#include "lidarnn/nn/pack.hpp"

namespace lidarnn::nn {

namespace {
// A finite float point's squared range in double is below 3 * FLT_MAX^2 (about 3.5e77); one
// with an infinite or NaN coordinate has an infinite or NaN one.
constexpr double kFiniteR2 = 1e78;
constexpr size_t kBlock = 64;

// No valid byte set in the block: its points need not be read (a sensor's blind sector, a
// capture's limited field of view: runs of empty cells along each ring).
bool none_valid(const uint8_t* valid, size_t m) {
  uint8_t any = 0;
  for (size_t i = 0; i < m; ++i) any |= valid[i];
  return any == 0;
}

// ok[i] for a block of cells: a loop without branches, which the compiler vectorizes
void mark(const float* p, const uint8_t* valid, size_t m, double lo, double hi, uint8_t* ok) {
  for (size_t i = 0; i < m; ++i) {
    const double x = p[3 * i], y = p[3 * i + 1], z = p[3 * i + 2];
    const double r2 = x * x + y * y + z * z;
    ok[i] = (valid == nullptr || valid[i] != 0) & (r2 >= lo) & (r2 <= hi) & (r2 < kFiniteR2);
  }
}

}  // namespace

size_t marked_indices(const uint8_t* ok, size_t m, uint32_t first, uint32_t* out) {
  size_t n = 0, i = 0;
#if defined(__AVX2__)
  const __m256i step = _mm256_set1_epi32(8);
  __m256i idx =
      _mm256_add_epi32(_mm256_set1_epi32(int(first)), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  for (; i + 8 <= m; i += 8) {
    const __m128i bytes = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(ok + i));
    const unsigned mask =
        ~unsigned(_mm_movemask_epi8(_mm_cmpeq_epi8(bytes, _mm_setzero_si128()))) & 0xFFu;
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + n),
                        _mm256_permutevar8x32_epi32(idx, pack_lanes(mask)));
    n += unsigned(__builtin_popcount(mask));
    idx = _mm256_add_epi32(idx, step);
  }
#endif
  for (; i < m; ++i) {  // branch-free: out has room for every cell
    out[n] = first + uint32_t(i);
    n += ok[i] != 0;
  }
  return n;
}

size_t usable_cells(const float* xyz, const uint8_t* valid, size_t cells, uint32_t* out,
                    double min_r2, double max_r2) {
  uint8_t ok[kBlock];
  size_t n = 0;
  for (size_t begin = 0; begin < cells; begin += kBlock) {
    const size_t m = std::min(kBlock, cells - begin);
    if (valid != nullptr && none_valid(valid + begin, m)) continue;
    mark(xyz + 3 * begin, valid == nullptr ? nullptr : valid + begin, m, min_r2, max_r2, ok);
    n += marked_indices(ok, m, uint32_t(begin), out + n);
  }
  return n;
}

}  // namespace lidarnn::nn
