// The frame cache: budget and marks through long runs, one writer and readers at once (run under
// ThreadSanitizer by `make tsan`).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <thread>

#include "lidarnn/cache/frame_cache.hpp"
#include "lidarnn/error.hpp"

namespace {

using namespace lidarnn;
using cache::FrameCache;

Frame filled_frame(int rings, int columns, int64_t index, float value) {
  Frame f;
  f.rings = rings;
  f.columns = columns;
  f.index = index;
  f.stamp_ns = 1000 + index;
  f.first.resize(f.cells());
  for (size_t c = 0; c < f.cells(); ++c) {
    f.first.valid[c] = 1;
    f.first.stamp_ns[c] = f.stamp_ns + int64_t(c);
    for (int k = 0; k < 3; ++k) f.first.xyz_m[3 * c + k] = value;
  }
  return f;
}

Eigen::Isometry3d at_x(double x) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation().x() = x;
  return T;
}

TEST(FrameCache, BudgetAndMarksThroughALongRun) {
  const size_t slot = FrameCache::slot_bytes(16, 900);
  cache::CacheConfig cfg;
  cfg.budget_bytes = 8 * slot + slot / 2;  // room for 8 frames
  cfg.max_bases = 5;
  FrameCache c(cfg);
  for (int i = 0; i < 2000; ++i) {
    const int s = c.write(filled_frame(16, 900, i, float(i)));
    ASSERT_GE(s, 0) << "frame " << i;
    EXPECT_EQ(c.marks(s), cache::kAll | cache::kData);
    c.set_pose(s, at_x(i));
    if (i % 3 == 0) {
      const int dropped = c.mark_base(s);
      EXPECT_TRUE(c.marks(s) & cache::kBase);
      if (i / 3 >= 5) {  // the farthest base is the oldest on a straight line
        ASSERT_GE(dropped, 0);
        EXPECT_EQ(c.marks(dropped), 0);
      }
    } else {
      c.clear(s);
      EXPECT_EQ(c.marks(s), 0);
    }
    const cache::CacheStats st = c.stats();
    ASSERT_LE(st.allocated_bytes, cfg.budget_bytes);
    ASSERT_LE(st.bases, 5u);
  }
  const cache::CacheStats st = c.stats();
  EXPECT_EQ(st.slots, 8u);
  EXPECT_EQ(st.bases, 5u);
  EXPECT_EQ(st.written, 2000);
  EXPECT_LE(st.allocated_bytes, 6 * slot);  // the working set: 5 bases + 1 being written
  // the bases are the 5 newest, oldest first
  const auto pins = c.pin_bases();
  ASSERT_EQ(pins.size(), 5u);
  for (size_t k = 0; k < 5; ++k) EXPECT_EQ(pins[k].data().frame_index, 1986 + 3 * int64_t(k));
}

// The slot table grows with the slots used, not with the budget: 2^44 bytes of budget cost a
// gigabyte of records and 2^62 a bad_alloc before it did.
TEST(FrameCache, HugeBudgetsCostOnlyTheSlotsUsed) {
  for (const size_t budget : {size_t{1} << 44, size_t{1} << 62, ~size_t{0}}) {
    cache::CacheConfig cfg;
    cfg.budget_bytes = budget;
    FrameCache c(cfg);
    for (int i = 0; i < 50; ++i) {
      const int s = c.write(filled_frame(16, 1800, i, float(i)));
      ASSERT_GE(s, 0);
      if (i % 10) c.clear(s);  // five kept, the rest reused
    }
    const cache::CacheStats st = c.stats();
    const size_t slot = FrameCache::slot_bytes(16, 1800);
    EXPECT_EQ(st.slots, std::min<size_t>(budget / slot, std::numeric_limits<int>::max()));
    EXPECT_EQ(st.slots_created, 6u);  // 5 kept + 1 for the frames cleared after writing
    EXPECT_EQ(st.allocated_bytes, 6 * slot);
    EXPECT_LE(st.table_bytes, 8 * 64u);
    EXPECT_GT(st.table_bytes, 0u);
  }
}

TEST(FrameCache, FullCacheRefusesAndCounts) {
  cache::CacheConfig cfg;
  cfg.budget_bytes = 2 * FrameCache::slot_bytes(4, 10);
  FrameCache c(cfg);
  EXPECT_GE(c.write(filled_frame(4, 10, 0, 1)), 0);
  EXPECT_GE(c.write(filled_frame(4, 10, 1, 1)), 0);
  EXPECT_EQ(c.write(filled_frame(4, 10, 2, 1)), -1);
  EXPECT_EQ(c.stats().full, 1);
  EXPECT_THROW(c.write(filled_frame(4, 11, 3, 1)), Error);  // another grid
  cache::CacheConfig tiny;
  tiny.budget_bytes = 100;
  FrameCache t(tiny);
  EXPECT_THROW(t.write(filled_frame(4, 10, 0, 1)), Error);
  EXPECT_THROW(c.pin(7), Error);
  EXPECT_THROW(FrameCache(cache::CacheConfig{1024, 0}), Error);
}

TEST(FrameCache, ClearWhilePinnedIsDeferred) {
  FrameCache c;
  const int s = c.write(filled_frame(4, 10, 0, 5));
  c.mark_base(s);
  {
    FrameCache::Pin p = c.pin(s);
    c.clear(s);
    EXPECT_EQ(c.pin_bases().size(), 0u);                            // no longer offered as a base
    EXPECT_EQ(p.data().xyz_m[0], 5.0f);                             // but the reader's data stays
    EXPECT_EQ(c.write(filled_frame(4, 10, 1, 6)), s == 0 ? 1 : 0);  // the slot is not reused
  }
  EXPECT_EQ(c.marks(s), 0);  // freed with the last pin
}

// One writer (frames, base decisions) and two readers (pinning the bases and checking every
// cell) at once; data races show under ThreadSanitizer, torn frames as a failed check here.
TEST(FrameCache, OneWriterTwoReaders) {
  cache::CacheConfig cfg;
  cfg.budget_bytes = 12 * FrameCache::slot_bytes(16, 100);
  cfg.max_bases = 3;
  FrameCache c(cfg);
  std::atomic<bool> done{false};
  std::atomic<int64_t> checked{0}, torn{0};
  auto reader = [&] {
    while (!done.load()) {
      for (const auto& pin : c.pin_bases()) {
        const cache::SlotData& d = pin.data();
        const float v = float(d.frame_index);
        for (float x : d.xyz_m) torn += (x != v);
        ++checked;
      }
    }
  };
  std::thread r1(reader), r2(reader);
  for (int i = 0; i < 3000; ++i) {
    int s;
    while ((s = c.write(filled_frame(16, 100, i, float(i)))) < 0) std::this_thread::yield();
    c.set_pose(s, at_x(i));
    if (i % 2)
      c.mark_base(s);
    else
      c.clear(s);
  }
  done = true;
  r1.join();
  r2.join();
  EXPECT_EQ(torn.load(), 0);
  EXPECT_GT(checked.load(), 0);
  EXPECT_LE(c.stats().allocated_bytes, cfg.budget_bytes);
}

}  // namespace
