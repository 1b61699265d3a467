// nn::usable_cells against a plain loop: valid, finite, inside the range gate, in cell order.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "lidarnn/nn/cells.hpp"

using namespace lidarnn;

namespace {
std::vector<uint32_t> plain(const std::vector<float>& xyz, const uint8_t* valid, double lo,
                            double hi) {
  std::vector<uint32_t> out;
  for (size_t c = 0; c < xyz.size() / 3; ++c) {
    const double x = xyz[3 * c], y = xyz[3 * c + 1], z = xyz[3 * c + 2];
    if (valid && !valid[c]) continue;
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) continue;
    const double r2 = x * x + y * y + z * z;
    if (r2 >= lo && r2 <= hi) out.push_back(uint32_t(c));
  }
  return out;
}
}  // namespace

TEST(UsableCells, EqualsAPlainLoopOnHolesNonFiniteAndGateBorders) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(-80, 80);
  const float inf = std::numeric_limits<float>::infinity();
  for (size_t cells :
       {size_t{0}, size_t{1}, size_t{7}, size_t{255}, size_t{257}, size_t{16 * 900}}) {
    std::vector<float> xyz(3 * cells);
    std::vector<uint8_t> valid(cells);
    for (size_t c = 0; c < cells; ++c) {
      for (int k = 0; k < 3; ++k) xyz[3 * c + k] = u(rng);
      valid[c] = rng() % 3 != 0;
      const unsigned r = rng() % 40;
      if (r == 0) xyz[3 * c + rng() % 3] = NAN;
      if (r == 1) xyz[3 * c + rng() % 3] = -inf;
      if (r == 2) xyz[3 * c] = 3e38f;  // finite, its square overflows float but not double
      if (r == 3) xyz[3 * c] = 10, xyz[3 * c + 1] = 0, xyz[3 * c + 2] = 0;  // r2 = 100 exactly
    }
    const double gates[][2] = {
        {-std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()},
        {100.0, 2500.0},
        {0.0, 100.0},
        {0.0, 1e18}};
    for (const auto& g : gates)
      for (const uint8_t* v :
           {static_cast<const uint8_t*>(valid.data()), static_cast<const uint8_t*>(nullptr)}) {
        std::vector<uint32_t> got(cells + nn::kUsableSlack);
        got.resize(nn::usable_cells(xyz.data(), v, cells, got.data(), g[0], g[1]));
        EXPECT_EQ(got, plain(xyz, v, g[0], g[1]))
            << cells << " cells, gate " << g[0] << ".." << g[1];
      }
  }
}

// Any nonzero mark counts (not only 1), from `first` on, for lengths around the vector width.
TEST(MarkedIndices, EveryNonzeroMarkInOrder) {
  std::mt19937 rng(13);
  for (size_t m : {size_t{0}, size_t{1}, size_t{8}, size_t{13}, size_t{256}}) {
    std::vector<uint8_t> mark(m);
    std::vector<uint32_t> want;
    for (size_t i = 0; i < m; ++i) {
      const unsigned r = rng() % 4;
      mark[i] = r == 0 ? 0 : r == 1 ? 1 : r == 2 ? 200 : 255;
      if (mark[i]) want.push_back(uint32_t(100 + i));
    }
    std::vector<uint32_t> out(m + nn::kUsableSlack);
    out.resize(nn::marked_indices(mark.data(), m, 100, out.data()));
    EXPECT_EQ(out, want) << m;
  }
}
