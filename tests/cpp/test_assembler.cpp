// The frame assembler on hand-made firings: when a frame counts as complete, and the byte bound
// on the frames it queues.
#include <gtest/gtest.h>

#include <memory>
#include <vector>

#include "lidarnn/frame/assembler.hpp"

using namespace lidarnn;

namespace {

AssemblerConfig config() {
  AssemblerConfig cfg;
  cfg.sensor = "test";
  cfg.channels = 16;
  cfg.column_step_cdeg = 20;  // 1800 columns
  auto cal = std::make_shared<Calibration>();
  for (int c = 0; c < 16; ++c) cal->vertical_deg.push_back(-15.0 + 2.0 * c);
  cal->horizontal_deg.assign(16, 0.0);
  cfg.calibration = cal;
  return cfg;
}

Firing firing(int azimuth_cdeg, int64_t stamp_ns) {
  Firing f{};
  f.stamp_ns = stamp_ns;
  f.azimuth_cdeg = static_cast<uint16_t>(azimuth_cdeg % 36000);
  f.channels = 16;
  for (int c = 0; c < 16; ++c) {
    f.raw[0][c] = 1000;
    f.slot_azimuth_cdeg[c] = f.azimuth_cdeg;
  }
  return f;
}

// `revolutions` turns from azimuth 0, one firing per column, ended by a firing past the split.
void rotate(FrameAssembler& a, int revolutions, int64_t& t) {
  for (int k = 0; k < revolutions * 1800; ++k, t += 55296) a.on_firing(firing(20 * k, t));
}

std::vector<Frame> drain(FrameAssembler& a) {
  std::vector<Frame> out;
  while (a.has_frame()) out.push_back(a.pop());
  return out;
}

}  // namespace

TEST(Assembler, WholeRevolutionsAreComplete) {
  FrameAssembler a(config());
  int64_t t = 0;
  rotate(a, 3, t);
  a.on_firing(firing(0, t));
  const auto frames = drain(a);
  ASSERT_EQ(frames.size(), 3u);
  for (const Frame& f : frames) EXPECT_TRUE(f.complete) << f.index;
}

// Azimuths jumping 179.9 deg per block (a crafted VLP-16 file of the malformed corpus): a split is
// crossed every few firings. Such frames began where the previous one ended and ended crossing the
// split, but a handful of firings is no revolution.
TEST(Assembler, FewFiringsBetweenSplitCrossingsAreNotComplete) {
  FrameAssembler a(config());
  int64_t t = 0;
  int az = 0;
  for (int block = 0; block < 400; ++block, az += 17990) {
    a.on_firing(firing(az, t += 55296));
    a.on_firing(firing(az + 20, t += 55296));
  }
  a.finish();
  const auto frames = drain(a);
  ASSERT_GT(frames.size(), 150u);
  for (const Frame& f : frames) {
    EXPECT_LT(f.firings, 10);
    EXPECT_FALSE(f.complete) << f.index;
  }
  EXPECT_EQ(a.counters().at("complete_frames"), 0);
}

// Firings in every `every`-th column of `revolutions` turns, then one past the split.
static std::vector<Frame> sparse(int every, int revolutions, int columns_seen = 1800) {
  FrameAssembler a(config());
  int64_t t = 0;
  for (int rev = 0; rev < revolutions; ++rev)
    for (int k = 0; k < 1800; ++k, t += 55296)
      if (k % every == 0 && k < columns_seen) a.on_firing(firing(20 * k, t));
  a.on_firing(firing(0, t));
  return drain(a);
}

TEST(Assembler, ACompleteFrameFillsAQuarterOfItsColumns) {
  for (const Frame& f : sparse(1, 2, 1000)) {  // a 200 deg field of view fills 56 %
    EXPECT_EQ(f.firings, 1000);
    EXPECT_TRUE(f.complete);
  }
  for (const Frame& f : sparse(4, 2)) {  // 450 of 1800: complete
    EXPECT_EQ(f.firings, 450);
    EXPECT_TRUE(f.complete);
  }
  for (const Frame& f : sparse(5, 2)) {  // 360 of 1800 (most packets lost): not
    EXPECT_EQ(f.firings, 360);
    EXPECT_FALSE(f.complete);
  }
}

TEST(Assembler, QueuedFramesAreBoundedInBytes) {
  AssemblerConfig cfg = config();
  const size_t frame_bytes = 16 * 1800 * (12 + 1 + 1 + 2 + 2 + 8);
  cfg.max_ready_bytes = frame_bytes + frame_bytes / 2;  // one frame, not two
  FrameAssembler a(cfg);
  int64_t t = 0;
  rotate(a, 3, t);  // closes two frames while nobody takes them
  EXPECT_EQ(a.ready_bytes(), frame_bytes);
  EXPECT_EQ(a.counters().at("frames_dropped_queue_full"), 1);
  EXPECT_EQ(drain(a).size(), 1u);
  EXPECT_EQ(a.ready_bytes(), 0u);
  a.on_firing(firing(0, t));  // the queue is empty again: the third frame is kept
  EXPECT_EQ(drain(a).size(), 1u);
  EXPECT_EQ(a.counters().at("frames_dropped_queue_full"), 1);
}
