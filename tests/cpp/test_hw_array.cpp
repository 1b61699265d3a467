// The hardware twin's array model: the cycle-accurate model must give the functional integer
// paper search's answer for every query, and brute force must take the stated cycles.
#include <gtest/gtest.h>

#include <random>

#include "lidarnn/error.hpp"
#include "lidarnn/hw/array_model.hpp"

namespace {

using namespace lidarnn;
using namespace lidarnn::hw;

// Random bases on a small "scan": positions are a ring of storage slots, points near a circle
// so neighbouring slots are near in space (as in a sensor's storage order).
std::vector<BaseStore> make_bases(int nb, int positions, double keep, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<BaseStore> out(static_cast<size_t>(nb));
  for (int b = 0; b < nb; ++b) {
    BaseStore& s = out[b];
    s.first_at.resize(static_cast<size_t>(positions));
    for (int p = 0; p < positions; ++p) {
      s.first_at[p] = static_cast<uint32_t>(s.xyz_mm.size());
      if (u(rng) > keep) continue;
      const double a = 6.283185307179586 * p / positions;
      s.xyz_mm.push_back({static_cast<int32_t>(10000 * std::cos(a) + 300 * (u(rng) - 0.5)),
                          static_cast<int32_t>(-10000 * std::sin(a) + 300 * (u(rng) - 0.5)),
                          static_cast<int32_t>(500 * (u(rng) - 0.5))});
      s.cell.push_back(static_cast<uint32_t>((p * 7) % positions));  // a permutation
    }
    for (auto& f : s.first_at)
      if (f >= s.xyz_mm.size()) f = 0;  // wraps to the first stored point
  }
  return out;
}

std::vector<ArrayQuery> make_queries(int n, int positions, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<ArrayQuery> q;
  for (int i = 0; i < n; ++i) {
    const int p = static_cast<int>(u(rng) * positions) % positions;
    const double a = 6.283185307179586 * p / positions;
    q.push_back({static_cast<uint32_t>(i),
                 static_cast<uint32_t>(p),
                 {static_cast<int32_t>(10000 * std::cos(a) + 400 * (u(rng) - 0.5)),
                  static_cast<int32_t>(-10000 * std::sin(a) + 400 * (u(rng) - 0.5)),
                  static_cast<int32_t>(600 * (u(rng) - 0.5))}});
  }
  return q;
}

TEST(HwArray, CycleModelEqualsFunctionalSearch) {
  ArrayParams p;
  p.rows = 4;
  p.lanes = 6;
  p.bases = 3;
  p.addr_bits = 10;
  const auto bases = make_bases(3, 500, 0.8, 1);
  const auto q = make_queries(150, 500, 2);
  for (uint64_t nnt : {uint64_t{0}, uint64_t{100 * 100}, uint64_t{300 * 300}}) {
    for (int L : {1, 2, 7, 50}) {
      ArrayConfig c;
      c.nnt_enable = nnt > 0;
      c.nnt_mm2 = nnt;
      c.lookahead = L;
      c.ready_period = 3;
      const ArrayRun run = simulate_array(p, bases, c, q);
      ASSERT_EQ(run.results.size(), q.size());
      std::vector<bool> seen(q.size());
      for (const ArrayResult& r : run.results) {
        ASSERT_FALSE(seen[r.qid]);
        seen[r.qid] = true;
        ArrayResult ref = search_reference(p, bases, c, q[r.qid]);
        ref.cycle = r.cycle;
        EXPECT_EQ(r, ref) << "qid " << r.qid << " nnt " << nnt << " L " << L;
      }
    }
  }
}

TEST(HwArray, EarlyStopComputesLess) {
  ArrayParams p;
  p.rows = 4;
  p.lanes = 6;
  p.bases = 3;
  p.addr_bits = 10;
  const auto bases = make_bases(3, 500, 0.8, 3);
  const auto q = make_queries(60, 500, 4);
  ArrayConfig bf;
  bf.nnt_enable = false;
  ArrayConfig hit = bf;
  hit.nnt_enable = true;
  hit.nnt_mm2 = 300 * 300;
  hit.lookahead = 10;
  const ArrayRun a = simulate_array(p, bases, bf, q), b = simulate_array(p, bases, hit, q);
  EXPECT_LT(b.cycles * 3, a.cycles);
}

TEST(HwArray, BruteForceCyclesAsStated) {
  for (int rows : {1, 3, 5}) {
    ArrayParams p;
    p.rows = rows;
    p.lanes = 4;
    p.bases = 2;
    p.addr_bits = 9;
    const auto bases = make_bases(2, 300, 0.9, 5);
    const auto q = make_queries(rows * 4, 300, 6);
    ArrayConfig c;
    c.nnt_enable = false;
    const ArrayRun run = simulate_array(p, bases, c, q);
    const uint64_t max_n = std::max(bases[0].xyz_mm.size(), bases[1].xyz_mm.size());
    EXPECT_EQ(run.cycles, brute_force_cycles(p, q.size(), max_n)) << rows;
    for (const ArrayResult& r : run.results)
      EXPECT_EQ(r.computations, bases[0].xyz_mm.size() + bases[1].xyz_mm.size());
  }
}

TEST(HwArray, PaperWorstCase) {
  // the paper's figure: 14,400 queries against 5 bases of 14,400 points on a 20 x 10 array
  ArrayParams p;
  const uint64_t t = brute_force_cycles(p, 14400, 14400);
  EXPECT_EQ(t, 720u * (7200 + 15) + 22);
  EXPECT_NEAR(t / 200e6 * 1e3, 25.92, 0.1);  // ms at 200 MHz (paper: 25 ms)
}

TEST(HwArray, BadInputIsRejected) {
  ArrayParams p;
  p.lanes = 7;
  EXPECT_THROW(p.check(), Error);
  p = ArrayParams{};
  p.qfifo_depth = 6;
  EXPECT_THROW(p.check(), Error);
  p = ArrayParams{};
  p.rows = 2;
  p.lanes = 4;
  p.bases = 2;
  p.addr_bits = 9;
  const auto bases = make_bases(2, 300, 0.9, 5);
  ArrayConfig c;
  c.lookahead = 0;  // R = 2: a hit's own cycle would be cut
  EXPECT_THROW(simulate_array(p, bases, c, make_queries(2, 300, 1)), Error);
  c.lookahead = 5;
  auto q = make_queries(2, 300, 1);
  q[0].pos = 300;
  EXPECT_THROW(simulate_array(p, bases, c, q), Error);
}

}  // namespace

// The front end (converter -> transform) feeds the array its frame's queries: every result of
// the whole chain is the functional search's answer for that query, and stalls cost cycles only.
#include "lidarnn/hw/frame_model.hpp"

namespace {

TEST(HwTop, ChainEqualsFunctionalSearch) {
  using namespace lidarnn;
  Calibration cal;
  for (int c = 0; c < 4; ++c) {
    cal.vertical_deg.push_back(-6.0 + 4.0 * c);
    cal.horizontal_deg.push_back(c % 2 ? 2.5 : -1.5);
  }
  cal.rx_m = 0.02;
  const ConversionTables t = ConversionTables::build(cal);
  const int rings = 4, columns = 90;
  std::mt19937 rng(17);
  std::uniform_int_distribution<int> raw_d(200, 4000);
  std::vector<uint16_t> raw(rings * columns), az(rings * columns);
  std::vector<uint8_t> valid(rings * columns), chan = {0, 1, 2, 3};
  for (int r = 0; r < rings; ++r)
    for (int c = 0; c < columns; ++c) {
      const size_t i = static_cast<size_t>(r) * columns + c;
      valid[i] = (rng() % 10) != 0;
      raw[i] = valid[i] ? static_cast<uint16_t>(raw_d(rng)) : 0;
      az[i] = static_cast<uint16_t>(c * 400);
    }
  hw::FrameRaw f{rings, columns, raw.data(), az.data(), valid.data(), chan.data()};
  const double T[16] = {0.6, -0.8, 0, 12.5, 0.8, 0.6, 0, -3.25, 0, 0, 1, 1.5, 0, 0, 0, 1};
  const fixed::PoseQ P = hw::quantize_pose(T);
  hw::ArrayParams p;
  p.rows = 3;
  p.lanes = 4;
  p.bases = 2;
  p.addr_bits = 9;
  p.qfifo_depth = 2;
  p.rfifo_depth = 2;
  std::vector<hw::BaseStore> bases = {hw::make_base(t, f, P), hw::make_base(t, f, P)};
  const std::vector<hw::ConvertIn> slots = hw::frame_slots(t, f);
  const std::vector<hw::ArrayQuery> q = hw::frame_queries(t, f, P);
  hw::ArrayConfig c;
  c.nnt_mm2 = 50 * 50;
  c.lookahead = 5;
  c.ready_period = 2;  // the result sink stalls: the FIFOs fill and the front end must stall
  const hw::ArrayRun run = hw::simulate_top(p, bases, c, t, P, slots);
  ASSERT_EQ(run.results.size(), q.size());
  std::vector<hw::ArrayQuery> by_qid(rings * columns);
  for (const auto& x : q) by_qid[x.qid] = x;
  for (const hw::ArrayResult& r : run.results) {
    hw::ArrayResult ref = hw::search_reference(p, bases, c, by_qid[r.qid]);
    ref.cycle = r.cycle;
    EXPECT_EQ(r, ref) << r.qid;
    EXPECT_TRUE(r.found);
    EXPECT_EQ(r.sq_dist_mm2, 0u);  // the frame is its own base: every point finds itself
  }
  // the standalone array fed the same queries at once is never slower
  EXPECT_LE(hw::simulate_array(p, bases, c, q).cycles, run.cycles);
}

TEST(HwTop, PoseQuantization) {
  const double T[16] = {1, 0, 0, 1.0, 0, 1, 0, -2.5, 0, 0, 1, 0.03125, 0, 0, 0, 1};
  const lidarnn::fixed::PoseQ P = lidarnn::hw::quantize_pose(T);
  EXPECT_EQ(P.r[0], 1 << 23);
  EXPECT_EQ(P.t[0], 16000);
  EXPECT_EQ(P.t[1], -40000);
  EXPECT_EQ(P.t[2], 500);
  const double bad[16] = {2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  EXPECT_THROW(lidarnn::hw::quantize_pose(bad), lidarnn::Error);
}

}  // namespace
