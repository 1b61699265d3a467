// AVX2 has no compress instruction (AVX-512's vpcompress): a vector's selected lanes are packed
// to its front by a permutation looked up from its 8-bit mask.
#pragma once

#if defined(__AVX2__)
#include <immintrin.h>

#include <cstdint>

namespace lidarnn::nn {

/// For each 8-bit mask, the lanes whose bit is set, in order (then zeros).
struct PackTable {
  alignas(32) uint32_t lane[256][8];
  PackTable() {
    for (unsigned m = 0; m < 256; ++m) {
      int o = 0;
      for (uint32_t l = 0; l < 8; ++l)
        if ((m >> l) & 1u) lane[m][o++] = l;
      for (; o < 8; ++o) lane[m][o] = 0;
    }
  }
};
inline const PackTable kPack;
/// The permutation (_mm256_permutevar8x32_*) that packs the lanes of `mask` to the front.
inline __m256i pack_lanes(unsigned mask) {
  return _mm256_load_si256(reinterpret_cast<const __m256i*>(kPack.lane[mask]));
}

}  // namespace lidarnn::nn
#endif
