// Velodyne decoders on hand-built packets: little-endian fields, timing per model, azimuth
// interpolation, dual-return pairs, detection of the slot layout, the YAML and bad bytes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/reader/reader.hpp"
#include "lidarnn/sensors/velodyne/velodyne.hpp"
#include "lidarnn/source/queue_source.hpp"
#include "lidarnn/sensors/velodyne/velodyne_common.hpp"

using namespace lidarnn;
using namespace lidarnn::velodyne;

namespace {

struct Collect final : FiringSink {
  std::vector<Firing> firings;
  void on_firing(const Firing& f) override { firings.push_back(f); }
};

void put16le(std::vector<uint8_t>& b, size_t off, int v) {
  b[off] = static_cast<uint8_t>(v & 0xFF);
  b[off + 1] = static_cast<uint8_t>(v >> 8);
}

// 1206-byte data packet; `dist(block, slot)` gives the raw distance; blocks step by `step`
// (dual: pairs share the azimuth).
template <typename F>
std::vector<uint8_t> packet(int az0, int step, uint8_t mode, uint8_t product, F dist,
                            uint32_t us_past_hour = 1000) {
  std::vector<uint8_t> b(kPacketBytes, 0);
  for (int k = 0; k < kBlocks; ++k) {
    const size_t o = kBlockBytes * k;
    b[o] = 0xFF;
    b[o + 1] = 0xEE;
    const int distinct = mode == kModeDual ? k / 2 : k;
    put16le(b, o + 2, (az0 + step * distinct) % 36000);
    for (int s = 0; s < kSlots; ++s) {
      put16le(b, o + 4 + 3 * s, dist(k, s));
      b[o + 4 + 3 * s + 2] = static_cast<uint8_t>(s);
    }
  }
  for (int i = 0; i < 4; ++i) b[kStampOffset + i] = static_cast<uint8_t>(us_past_hour >> (8 * i));
  b[kModeOffset] = mode;
  b[kProductOffset] = product;
  return b;
}

std::vector<uint8_t> vlp16(int az0, int step = 80, uint8_t mode = kModeStrongest,
                           uint8_t product = 0x22) {
  return packet(az0, step, mode, product, [](int, int s) { return 1000 + 37 * (s % 16); });
}

Packet as_packet(const std::vector<uint8_t>& b, int64_t capture_ns = 0) {
  Packet p;
  p.data = b.data();
  p.size = b.size();
  p.capture_ns = capture_ns;
  return p;
}

// Enough packets for the rpm estimate; then `last` is decoded.
std::vector<Firing> decode_after_warmup(Decoder& d, const std::vector<uint8_t>& warm,
                                        const std::vector<uint8_t>& last, int64_t capture_ns = 0) {
  Collect sink;
  for (int i = 0; i < 8 && !d.calibrated(); ++i) d.feed(as_packet(warm, capture_ns), sink);
  EXPECT_TRUE(d.calibrated());
  EXPECT_TRUE(sink.firings.empty());  // nothing decoded before the rpm is known
  EXPECT_EQ(d.feed(as_packet(last, capture_ns), sink), PacketKind::kData);
  return sink.firings;
}

}  // namespace

TEST(VelodyneCommon, LittleEndianFieldsAndFlags) {
  const uint8_t b[4] = {0x34, 0x12, 0x78, 0x56};
  EXPECT_EQ(le16(b), 0x1234);
  EXPECT_EQ(le32(b), 0x56781234u);
  auto p = vlp16(100);
  EXPECT_TRUE(is_data_packet(p.data(), p.size()));
  EXPECT_FALSE(is_data_packet(p.data(), p.size() - 1));
  p[500] = 0x00;  // block 5's flag
  EXPECT_FALSE(is_data_packet(p.data(), p.size()));
}

TEST(VelodyneCommon, HourStampNearestToCaptureHandlesRollover) {
  constexpr int64_t h = 3600LL * 1000000000LL;
  const int64_t base = 471000 * h;  // some hour boundary
  EXPECT_EQ(*hour_stamp_ns(1500000000u, base + 1500 * 1000000000LL), base + 1500 * 1000000000LL);
  // capture just after the top of the hour, packet stamped just before it: previous hour
  EXPECT_EQ(*hour_stamp_ns(3599900000u, base + 100000000), base - 100000000);
  // capture just before the hour, packet just after it: next hour
  EXPECT_EQ(*hour_stamp_ns(50000u, base - 1000000), base + 50000000);
  EXPECT_FALSE(hour_stamp_ns(3600000000u, base).has_value());
  // no capture clock (raw payloads): the time past the hour, never negative
  EXPECT_EQ(*hour_stamp_ns(2266163099u, 0), 2266163099000LL);
  EXPECT_EQ(*hour_stamp_ns(0u, 0), 0);
}

TEST(VelodyneDetect, ProductByteAndSlotLayout) {
  const auto& vlp = vlp16_sensor_entry();
  const auto& hdl = hdl32e_sensor_entry();
  const auto& v32 = vlp32c_sensor_entry();
  auto det = [](const SensorEntry& e, const std::vector<uint8_t>& b) {
    return e.detect(b.data(), b.size());
  };
  const auto p22 = vlp16(0, 80, kModeStrongest, kProductVlp16);
  EXPECT_TRUE(det(vlp, p22));
  EXPECT_FALSE(det(hdl, p22));
  // old VLP-16 firmware says 0x21: slots s and s+16 repeat one laser
  const auto p21 = vlp16(0, 80, kModeStrongest, kProductHdl32e);
  EXPECT_EQ(firing_layout(p21.data()), 1);
  EXPECT_TRUE(det(vlp, p21));
  EXPECT_FALSE(det(hdl, p21));
  // HDL-32E: 32 different lasers per block, each laser alike from block to block
  const auto h =
      packet(0, 20, kModeStrongest, kProductHdl32e, [](int, int s) { return 1000 + 150 * s; });
  EXPECT_EQ(firing_layout(h.data()), -1);
  EXPECT_TRUE(det(hdl, h));
  EXPECT_FALSE(det(vlp, h));
  const auto empty = packet(0, 20, kModeStrongest, kProductHdl32e, [](int, int) { return 0; });
  EXPECT_EQ(firing_layout(empty.data()), 0);  // undecided: neither claims it
  EXPECT_FALSE(det(hdl, empty) || det(vlp, empty));
  const auto c = packet(0, 20, kModeStrongest, kProductVlp32c, [](int, int s) { return 500 + s; });
  EXPECT_TRUE(det(v32, c));
  EXPECT_FALSE(det(vlp, c) || det(hdl, c));
  auto cut = p22;
  cut.resize(1200);
  EXPECT_FALSE(det(vlp, cut));
}

TEST(VelodyneVlp16, SingleReturnTimingAndAzimuth) {
  VelodyneDecoder d(kVlp16Model, {});
  EXPECT_EQ(d.counters().at("no_calibration_default_angles"), 1);
  const int64_t cap = 1700000000LL * 1000000000LL;
  const auto firings = decode_after_warmup(d, vlp16(0), vlp16(1000), cap);
  EXPECT_DOUBLE_EQ(d.rpm(), 1200);  // 80 cdeg per 110.592 us block = 1205 rpm, snapped
  EXPECT_EQ(d.column_step_cdeg(), 40);
  EXPECT_EQ(d.firings_per_packet(), 24);
  EXPECT_EQ(d.return_mode(), "strongest");
  ASSERT_EQ(firings.size(), 24u);
  const Firing& f0 = firings[0];
  EXPECT_EQ(f0.channels, 16);
  EXPECT_EQ(f0.returns, 1);
  EXPECT_EQ(f0.raw[0][3], 1000 + 37 * 3);  // LE distance
  EXPECT_EQ(f0.intensity[0][3], 3);
  EXPECT_EQ(f0.azimuth_cdeg, 1000);
  // laser 15 of firing 0: 80 * 15 * 2.304 / 110.592 = 25 cdeg
  EXPECT_EQ(f0.slot_azimuth_cdeg[15], 1025);
  EXPECT_EQ(f0.dt_ns[15], 15 * 2304);
  const Firing& f1 = firings[1];  // second firing of block 0: half a block later
  EXPECT_EQ(f1.azimuth_cdeg, 1040);
  EXPECT_EQ(f1.stamp_ns - f0.stamp_ns, 55296);
  EXPECT_EQ(f1.intensity[0][0], 16);  // slots 16-31
  // packet time: 1000 us past the hour nearest the capture time
  const int64_t hour = cap / (3600LL * 1000000000LL) * (3600LL * 1000000000LL);
  EXPECT_EQ(f0.stamp_ns, hour + 1000000);
  EXPECT_EQ(firings[23].stamp_ns - f0.stamp_ns, 23 * 55296);
  EXPECT_EQ(firings[22].azimuth_cdeg, 1000 + 11 * 80);  // last block reuses the previous step
  EXPECT_EQ(firings[23].azimuth_cdeg, 1000 + 11 * 80 + 40);
}

TEST(VelodyneVlp16, DualReturnPairsShareTimeAndAzimuth) {
  VelodyneDecoder d(kVlp16Model, {});
  auto dual = [](int az0) {
    return packet(az0, 40, kModeDual, 0x22,
                  [](int k, int s) { return k % 2 ? 2000 + s : 1000 + s; });
  };
  const auto firings = decode_after_warmup(d, dual(0), dual(500));
  EXPECT_EQ(d.return_mode(), "dual");
  EXPECT_EQ(d.firings_per_packet(), 12);
  EXPECT_DOUBLE_EQ(d.rpm(), 600);
  ASSERT_EQ(firings.size(), 12u);  // 6 pairs x 2 firings
  const Firing& f = firings[2];    // pair 1, firing 0
  EXPECT_EQ(f.returns, 2);
  EXPECT_EQ(f.raw[0][5], 1000 + 5);  // even block: first
  EXPECT_EQ(f.raw[1][5], 2000 + 5);  // odd block: second
  EXPECT_EQ(f.azimuth_cdeg, 540);    // next distinct azimuth is 40 away (block + 2)
  EXPECT_EQ(f.stamp_ns - firings[0].stamp_ns, 2 * 55296);
  EXPECT_EQ(firings[3].azimuth_cdeg, 560);
  EXPECT_EQ(firings[3].raw[0][0], 1000 + 16);
}

TEST(VelodyneHdl32e, OneFiringPerBlockTiming) {
  VelodyneDecoder d(kHdl32eModel, {});
  auto p = [](int az0) {
    return packet(az0, 20, kModeLast, 0x21, [](int, int s) { return 1000 + s; });
  };
  const auto firings = decode_after_warmup(d, p(0), p(3000));
  EXPECT_DOUBLE_EQ(d.rpm(), 720);  // 20 cdeg per 46.08 us = 723 rpm
  EXPECT_EQ(d.column_step_cdeg(), 20);
  EXPECT_EQ(d.return_mode(), "last");
  ASSERT_EQ(firings.size(), 12u);
  EXPECT_EQ(firings[0].channels, 32);
  EXPECT_EQ(firings[1].stamp_ns - firings[0].stamp_ns, 46080);
  EXPECT_EQ(firings[0].dt_ns[31], 31 * 1152);
  EXPECT_EQ(firings[0].raw[0][31], 1031);
  // laser 31: 20 * 31 * 1.152 / 46.08 = 15.5 -> 16
  EXPECT_EQ(firings[0].slot_azimuth_cdeg[31], 3016);
}

TEST(VelodyneVlp32c, LaserPairsFireTogether) {
  VelodyneDecoder d(kVlp32cModel, {});
  EXPECT_DOUBLE_EQ(d.calibration()->horizontal_deg[1], -4.2);
  EXPECT_DOUBLE_EQ(d.calibration()->distance_resolution_m, 0.004);
  auto p = [](int az0) {
    return packet(az0, 20, kModeStrongest, 0x28, [](int, int s) { return 100 + s; });
  };
  const auto firings = decode_after_warmup(d, p(0), p(100));
  EXPECT_DOUBLE_EQ(d.rpm(), 600);  // 20 cdeg per 55.296 us = 603 rpm
  EXPECT_EQ(firings[0].dt_ns[0], 0);
  EXPECT_EQ(firings[0].dt_ns[1], 0);  // pair partner
  EXPECT_EQ(firings[0].dt_ns[2], 2304);
  EXPECT_EQ(firings[0].dt_ns[31], 15 * 2304);
  EXPECT_EQ(firings[0].slot_azimuth_cdeg[31], 100 + 13);  // 20 * 15 * 2.304 / 55.296 = 12.5 -> 13
  EXPECT_EQ(firings[1].stamp_ns - firings[0].stamp_ns, 55296);
}

TEST(VelodyneVlp16, BadBytesAreCountedNotThrown) {
  VelodyneDecoder d(kVlp16Model, {});
  Collect sink;
  const auto good = vlp16(0);
  for (int i = 0; i < 3; ++i) d.feed(as_packet(good), sink);
  auto cut = good;
  cut.resize(1000);
  EXPECT_EQ(d.feed(as_packet(cut), sink), PacketKind::kMalformed);
  EXPECT_EQ(d.counters().at("velodyne_bad_length"), 1);
  auto broken = vlp16(2000);
  broken[kBlockBytes * 4 + 1] = 0x00;  // block 4's flag
  sink.firings.clear();
  EXPECT_EQ(d.feed(as_packet(broken), sink), PacketKind::kData);
  EXPECT_EQ(sink.firings.size(), 8u);  // blocks 0-3
  EXPECT_EQ(d.counters().at("bad_block_flag"), 1);
  auto wrap = vlp16(35840);  // azimuth 36000 at the wrap is real data, > 36000 is not
  EXPECT_EQ(wrap[kBlockBytes * 2 + 2] | (wrap[kBlockBytes * 2 + 3] << 8), 0);  // packet() wraps
  put16le(wrap, kBlockBytes * 2 + 2, 36000);
  put16le(wrap, kBlockBytes * 3 + 2, 36100);
  sink.firings.clear();
  d.feed(as_packet(wrap), sink);
  EXPECT_EQ(sink.firings.size(), 6u);
  EXPECT_EQ(sink.firings[4].azimuth_cdeg, 0);
  EXPECT_EQ(d.counters().at("bad_block_azimuth"), 1);
  const std::vector<uint8_t> foreign(1206, 0x11);
  EXPECT_EQ(d.feed(as_packet(foreign), sink), PacketKind::kForeign);
  const std::vector<uint8_t> position(512, 0);
  EXPECT_EQ(d.feed(as_packet(position), sink), PacketKind::kInfo);
}

TEST(VelodyneYaml, RotCorrectionSignUnitsAndIgnoredOffsets) {
  const std::string path = ::testing::TempDir() + "velodyne_test.yaml";
  {
    std::ofstream out(path);
    out.precision(17);
    out << "lasers:\n";
    for (int i = 0; i < 16; ++i)  // the VLP-16's own laser table, in radians
      out << "- {laser_id: " << i << ", rot_correction: " << (i == 2 ? 0.1 : 0.0)
          << ", vert_correction: " << kVlp16Model.vertical_deg[i] * M_PI / 180
          << ", dist_correction: " << (i == 3 ? 0.01 : 0.0) << ", vert_offset_correction: 0.0}\n";
    out << "num_lasers: 16\ndistance_resolution: 0.002\n";
  }
  const YamlCalibration y = read_velodyne_yaml(path, 16);
  EXPECT_NEAR(y.cal.vertical_deg[0], -15.0, 1e-9);
  EXPECT_NEAR(y.cal.vertical_deg[1], 1.0, 1e-9);
  EXPECT_NEAR(y.cal.horizontal_deg[2], -0.1 * 180 / M_PI, 1e-9);  // ROS turns by -rot_correction
  EXPECT_EQ(y.offsets_ignored, 1);
  EXPECT_DOUBLE_EQ(y.cal.distance_resolution_m, 0.002);
  DecoderOptions opt;
  opt.calibration_file = path;
  VelodyneDecoder d(kVlp16Model, opt);
  EXPECT_EQ(d.counters().at("calibration_offsets_ignored"), 1);
  EXPECT_EQ(d.counters().count("no_calibration_default_angles"), 0u);
  EXPECT_THROW(read_velodyne_yaml(path, 32), Error);  // lasers 16-31 missing
  EXPECT_THROW(read_velodyne_yaml(path + ".absent", 16), Error);
  // fuzz_calibration's finding: a document that is not a map is a clear error, not a
  // yaml-cpp BadSubscript (fuzz/regressions/calibration/yaml-scalar-root)
  for (const char* doc : {"R\n", "- 1\n- 2\n", "lasers: 3\n", ""}) {
    std::ofstream(path) << doc;
    EXPECT_THROW(read_velodyne_yaml(path, 16), Error) << doc;
  }
  std::remove(path.c_str());
}

// Azimuths jumping 179.90 deg per block (a crafted file of the malformed corpus): no step the
// estimator accepts. It gives up after 32 packets, counted, instead of holding every packet back.
TEST(VelodyneVlp16, RpmEstimateGivesUpAfter32Packets) {
  VelodyneDecoder d(kVlp16Model, DecoderOptions{});
  Collect sink;
  int fed = 0;
  for (int az = 0; fed < 100 && !d.calibrated(); ++fed, az = (az + 12 * 17990) % 36000)
    d.feed(as_packet(vlp16(az, 17990)), sink);
  EXPECT_EQ(fed, 32);
  EXPECT_EQ(d.counters().at("rpm_not_measured"), 1);
  EXPECT_EQ(d.rpm(), 600);  // the factory speed
  EXPECT_EQ(d.column_step_cdeg(), 20);
  VelodyneDecoder good(kVlp16Model, DecoderOptions{});
  for (int i = 0; i < 8 && !good.calibrated(); ++i) good.feed(as_packet(vlp16(80 * 12 * i)), sink);
  EXPECT_TRUE(good.calibrated());
  EXPECT_EQ(good.counters().count("rpm_not_measured"), 0u);
}

// The same packets through the reader: frames come out as they close, a packet's worth at a
// time after the 32 packets of the rpm wait (they took 8.9 GB when the wait lasted 60,000
// packets and its replay queued every frame), and none of a few firings is complete.
TEST(VelodyneVlp16, ReaderHandsOutFramesAsTheyClose) {
  std::vector<std::vector<uint8_t>> packets;
  for (int i = 0, az = 0; i < 100; ++i, az = (az + 12 * 17990) % 36000)
    packets.push_back(vlp16(az, 17990));
  size_t pulled = 0;
  auto src = make_fed_source(
      [&](FedPacket& out) {
        if (pulled == packets.size()) return false;
        out.payload = packets[pulled++];
        return true;
      },
      "crafted");
  Reader r(std::move(src), ReaderOptions{});
  std::optional<Frame> f = r.next();
  ASSERT_TRUE(f);
  EXPECT_LE(pulled, 33u);
  int frames = 1;
  bool complete = f->complete;
  while ((f = r.next())) {
    ++frames;
    complete |= f->complete;
  }
  EXPECT_FALSE(complete);
  EXPECT_GT(frames, 400);
  const Counters st = r.stats();
  EXPECT_EQ(st.at("rpm_not_measured"), 1);
  EXPECT_EQ(st.at("frames"), frames);
  EXPECT_EQ(st.at("complete_frames"), 0);
  EXPECT_EQ(st.count("calibration_wait_limit"), 0u);
}

namespace {

// A YAML of `n` lasers with `model`'s nominal angles (radians, rot_correction = -offset),
// `pad` all-zero entries after them, and num_lasers if `num_lasers` >= 0.
std::string model_yaml(const std::string& name, const VelodyneModel& model, int pad,
                       int num_lasers) {
  const std::string path = ::testing::TempDir() + name;
  std::ofstream out(path);
  out.precision(17);
  out << "lasers:\n";
  for (int i = 0; i < model.channels + pad; ++i) {
    const bool real = i < model.channels;
    out << "- {laser_id: " << i
        << ", rot_correction: " << (real ? -model.horizontal_deg[i] * M_PI / 180 : 0.0)
        << ", vert_correction: " << (real ? model.vertical_deg[i] * M_PI / 180 : 0.0) << "}\n";
  }
  if (num_lasers >= 0) out << "num_lasers: " << num_lasers << "\n";
  return path;
}

std::string decoder_error(const VelodyneModel& model, const std::string& yaml) {
  DecoderOptions opt;
  opt.calibration_file = yaml;
  try {
    VelodyneDecoder d(model, opt);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(VelodyneYaml, CalibrationForAnotherModelIsAnError) {
  // a VLP-32C file on a VLP-16: with and without num_lasers, never its first 16 lasers
  for (int num : {32, -1}) {
    const std::string y = model_yaml("vlp32c.yaml", kVlp32cModel, 0, num);
    const std::string msg = decoder_error(kVlp16Model, y);
    EXPECT_NE(msg.find(y + ": a calibration for 32 lasers, the vlp16 has 16"), std::string::npos)
        << msg;
  }
  // a VLP-16 file on a VLP-32C: both counts named
  const std::string y16 = model_yaml("vlp16.yaml", kVlp16Model, 0, 16);
  EXPECT_NE(decoder_error(kVlp32cModel, y16).find("the vlp32c has 32"), std::string::npos)
      << decoder_error(kVlp32cModel, y16);
  const std::string y16n = model_yaml("vlp16n.yaml", kVlp16Model, 0, -1);
  EXPECT_NE(decoder_error(kVlp32cModel, y16n).find("the vlp32c has 32 lasers, the file 16"),
            std::string::npos)
      << decoder_error(kVlp32cModel, y16n);
  // same count, another model: the laser table tells them apart
  const std::string y32 = model_yaml("vlp32c.yaml", kVlp32cModel, 0, 32);
  EXPECT_NE(decoder_error(kHdl32eModel, y32)
                .find(y32 + ": laser 0 at -25.00 deg, the hdl32e's laser 0 at -30.67 deg"),
            std::string::npos)
      << decoder_error(kHdl32eModel, y32);
  // each model's own file passes, ROS's 32db.yaml layout (64 entries, num_lasers 32) included
  EXPECT_EQ(decoder_error(kVlp32cModel, y32), "");
  EXPECT_EQ(decoder_error(kVlp16Model, y16), "");
  EXPECT_EQ(decoder_error(kHdl32eModel, model_yaml("32db.yaml", kHdl32eModel, 32, 32)), "");
  EXPECT_EQ(decoder_error(kHdl32eModel, model_yaml("32db_nonum.yaml", kHdl32eModel, 32, -1)), "");
}
