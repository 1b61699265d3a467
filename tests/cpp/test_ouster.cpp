// Ouster: the metadata JSON (both layouts, bad fields) and the frame builder on hand-built packets
// of every profile: columns at their measurement id, rows by elevation, destaggering, missing and
// reordered columns. The byte layouts themselves are checked against ouster-sdk in
// tests/python/test_ouster.py; here packets are written with the decoder's own layout table.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <unistd.h>

#include <fstream>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/sensors/ouster/ouster.hpp"
#include "test_data.hpp"

using namespace lidarnn;
using namespace lidarnn::ouster;

namespace {

constexpr int kBeams = 4, kColumns = 32, kPerPacket = 8;

// Flat (older) layout: beam 0 on top, beams 1 and 2 at the same elevation, shifts of +-3.
std::string flat_json(const std::string& profile) {
  return R"({"beam_altitude_angles": [10.0, 0.0, 0.0, -10.0],
    "beam_azimuth_angles": [1.0, -1.0, 2.0, 0.5], "lidar_origin_to_beam_origin_mm": 12.5,
    "lidar_to_sensor_transform": [-1,0,0,0, 0,-1,0,0, 0,0,1,36.18, 0,0,0,1],
    "data_format": {"pixels_per_column": 4, "columns_per_frame": 32, "columns_per_packet": 8,
      "pixel_shift_by_row": [3, 0, -3, 1], "column_window": [0, 31],
      "udp_profile_lidar": ")" +
         profile + R"("}, "lidar_mode": "32x10", "prod_line": "OS-TEST"})";
}

// ctest runs each test in a process of its own, several at once: the pid keeps their files apart
std::string write_temp(const std::string& text) {
  static int n = 0;
  const std::string path = ::testing::TempDir() + "ouster_" + std::to_string(::getpid()) + "_" +
                           std::to_string(n++) + ".json";
  std::ofstream(path) << text;
  return path;
}

void put(std::vector<uint8_t>& b, size_t at, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) b[at + i] = static_cast<uint8_t>(v >> (8 * i));
}

uint32_t range_of(int beam, int mid, int ret) { return 8 * (1000 + 100 * beam + mid + 500 * ret); }

// One lidar packet: columns first_mid.. of frame `frame_id`, ranges range_of().
std::vector<uint8_t> packet(const Metadata& m, int first_mid, uint32_t frame_id) {
  const Layout& l = layout_of(m.profile);
  std::vector<uint8_t> b(m.packet_bytes(), 0);
  if (!l.legacy) {
    put(b, 0, 1, l.fusa ? 1 : 2);  // packet type: lidar
    put(b, l.fusa ? 4 : 2, frame_id, l.fusa ? 4 : 2);
  }
  for (int c = 0; c < kPerPacket; ++c) {
    const size_t col = l.packet_header + static_cast<size_t>(c) * l.column_bytes(kBeams);
    const int mid = first_mid + c;
    put(b, col, 1'000'000'000ull + mid * 1000ull, 8);
    put(b, col + 8, mid, 2);
    if (l.legacy) {
      put(b, col + 10, frame_id, 2);
      put(b, col + l.column_bytes(kBeams) - 4, 0xFFFFFFFF, 4);
    } else {
      put(b, col + 10, 1, 2);  // status: valid
    }
    for (int beam = 0; beam < kBeams; ++beam) {
      const size_t px = col + l.column_header + static_cast<size_t>(beam) * l.pixel_bytes;
      for (int r = 0; r < l.returns; ++r) {
        put(b, px + l.range_at[r], range_of(beam, mid, r) / l.range_scale,
            l.range_bytes == 4 ? 3 : 2);
        b[px + l.reflectivity_at[r]] = static_cast<uint8_t>(10 * beam + r);
        if (l.signal_at[r] >= 0) put(b, px + l.signal_at[r], 300 + beam, 2);
      }
      if (l.near_ir_at >= 0) put(b, px + l.near_ir_at, 7, l.near_ir_bytes);
    }
  }
  return b;
}

struct Decoded {
  std::vector<Frame> frames;
  Counters counters;
};

Decoded decode(const std::string& profile, const std::vector<int>& packet_order, int copies = 1) {
  DecoderOptions o;
  o.metadata = write_temp(flat_json(profile));
  OusterDecoder dec(o);
  AssemblerConfig cfg;
  cfg.sensor = dec.model();
  auto frames = dec.make_frame_builder(cfg);
  Decoded run;
  for (int k = 0; k < copies; ++k)
    for (int p : packet_order) {
      const std::vector<uint8_t> b = packet(dec.metadata(), p * kPerPacket, 7 + k);
      Packet pkt;
      pkt.data = b.data();
      pkt.size = b.size();
      EXPECT_EQ(dec.feed(pkt, *frames), PacketKind::kData);
    }
  frames->finish();
  while (frames->has_frame()) run.frames.push_back(frames->pop());
  run.counters = frames->counters();
  for (const auto& [k, v] : dec.counters()) run.counters[k] += v;
  return run;
}

// ring of each beam: by elevation (-10 lowest), ties by beam
constexpr int kRingOfBeam[kBeams] = {3, 1, 2, 0};
constexpr int kShift[kBeams] = {3, 0, -3, 1};

int column_of(int beam, int mid) { return ((mid + kShift[beam]) % kColumns + kColumns) % kColumns; }

}  // namespace

TEST(OusterMetadata, ReadsBothLayouts) {
  const Metadata flat = parse_metadata(flat_json("LEGACY"), "flat.json");
  EXPECT_EQ(flat.beams(), 4);
  EXPECT_EQ(flat.beam_to_lidar_transform[3], 12.5);  // made from the beam origin offset
  EXPECT_EQ(flat.packet_bytes(), 8 * (16 + 4 * 12 + 4));
  LIDARNN_DATA_FILE(nested, "ouster-sdk-pcaps/OS-1-128_767798045_1024x10_20230712_120049.json");
  const Metadata m = read_metadata(nested);
  EXPECT_EQ(m.profile, Profile::kFusaRng15Rfl8Nir8Dual);
  EXPECT_EQ(m.beams(), 128);
  EXPECT_EQ(m.columns_per_frame, 1024);
  EXPECT_EQ(m.packet_bytes(), 16640);
  EXPECT_DOUBLE_EQ(m.lidar_to_sensor_transform[11], 38.195);
  EXPECT_EQ(m.udp_port_lidar, 7502);
  EXPECT_EQ(m.prod_line, "OS-1-128");
}

TEST(OusterMetadata, BadFilesNameTheFileAndField) {
  auto fails = [](const std::string& text, const std::string& want) {
    try {
      parse_metadata(text, "x.json");
      ADD_FAILURE() << "no error for " << text;
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find("x.json"), std::string::npos) << msg;
      EXPECT_NE(msg.find(want), std::string::npos) << msg;
    }
  };
  fails("[1, 2", "not JSON");
  fails(R"({"beam_altitude_angles": 3})", "data_format.pixels_per_column' is missing");
  fails(R"({"lidar_mode": "1024x10"})", "not Ouster sensor metadata");
  std::string j = flat_json("LEGACY");
  fails(j.replace(j.find("[3, 0, -3, 1]"), 13, "[3, 0, -3]"), "pixel_shift_by_row' has 3");
  fails(flat_json("RNG19_RFL8_SIG16_ZONE16_DUAL"), "'RNG19_RFL8_SIG16_ZONE16_DUAL' is not decoded");
  std::string t = flat_json("LEGACY");
  fails(t.replace(t.find("0,0,0,1]"), 8, "0,0,1,1]"), "homogeneous");
}

TEST(OusterFrames, EveryProfilePlacesColumnsByMeasurementId) {
  for (const char* profile : {"LEGACY", "RNG19_RFL8_SIG16_NIR16", "RNG19_RFL8_SIG16_NIR16_DUAL",
                              "RNG15_RFL8_NIR8", "FUSA_RNG15_RFL8_NIR8_DUAL"}) {
    SCOPED_TRACE(profile);
    const Decoded run = decode(profile, {0, 1, 2, 3});
    ASSERT_EQ(run.frames.size(), 1u);
    const Frame& f = run.frames[0];
    const Layout& l = layout_of(profile_from_name(profile, "test"));
    EXPECT_TRUE(f.complete);
    EXPECT_EQ(f.rings, kBeams);
    EXPECT_EQ(f.columns, kColumns);
    EXPECT_EQ(f.second.has_value(), l.returns == 2);
    for (int beam = 0; beam < kBeams; ++beam) {
      EXPECT_EQ(f.channel_of_ring[kRingOfBeam[beam]], beam);
      for (int mid = 0; mid < kColumns; ++mid) {
        const size_t cell = kRingOfBeam[beam] * kColumns + column_of(beam, mid);
        for (int r = 0; r < l.returns; ++r) {
          const ReturnGrid& g = r == 0 ? f.first : *f.second;
          ASSERT_EQ(g.range_mm[cell], range_of(beam, mid, r));
          EXPECT_EQ(g.intensity[cell], 10 * beam + r);
          EXPECT_EQ(g.valid[cell], 1);
          EXPECT_EQ(g.stamp_ns[cell], 1'000'000'000 + mid * 1000);
          EXPECT_NEAR(
              std::sqrt(std::pow(g.xyz_m[3 * cell], 2) + std::pow(g.xyz_m[3 * cell + 1], 2) +
                        std::pow(g.xyz_m[3 * cell + 2] - 0.03618, 2)),
              range_of(beam, mid, r) / 1000.0, 0.0125 + 1e-4);  // the beam origin offset
        }
        EXPECT_EQ(f.first.signal.empty(), l.signal_at[0] < 0);
        if (l.near_ir_at >= 0) EXPECT_EQ(f.first.near_ir[cell], 7 * l.near_ir_scale);
      }
    }
  }
}

TEST(OusterFrames, MissingAndReorderedPacketsShiftNothing) {
  const Decoded whole = decode("RNG19_RFL8_SIG16_NIR16", {0, 1, 2, 3});
  const Decoded run = decode("RNG19_RFL8_SIG16_NIR16", {0, 2, 1});  // 3 comes no more
  ASSERT_EQ(run.frames.size(), 1u);
  const Frame& f = run.frames[0];
  EXPECT_FALSE(f.complete);  // the window's last column never came
  EXPECT_EQ(run.counters.at("reordered_firings"), kPerPacket);
  EXPECT_EQ(f.gap_firings, 0);
  for (int beam = 0; beam < kBeams; ++beam)
    for (int mid = 0; mid < kColumns; ++mid) {
      const size_t cell = kRingOfBeam[beam] * kColumns + column_of(beam, mid);
      EXPECT_EQ(f.first.range_mm[cell], mid < 24 ? whole.frames[0].first.range_mm[cell] : 0u);
      EXPECT_EQ(f.first.valid[cell], mid < 24);
    }
  const Decoded gap = decode("LEGACY", {0, 2, 3});
  EXPECT_EQ(gap.frames[0].gap_firings, kPerPacket);
}

TEST(OusterFrames, ANewFrameIdClosesTheFrame) {
  const Decoded run = decode("LEGACY", {0, 1, 2, 3}, 3);
  ASSERT_EQ(run.frames.size(), 3u);
  for (const Frame& f : run.frames) EXPECT_TRUE(f.complete);
  EXPECT_EQ(run.counters.at("complete_frames"), 3);
}

TEST(OusterDecoder, WrongSizesAreCountedWithAHint) {
  DecoderOptions o;
  o.metadata = write_temp(flat_json("LEGACY"));
  OusterDecoder dec(o);
  auto frames = dec.make_frame_builder(AssemblerConfig{});
  const std::vector<uint8_t> other(layout_of(Profile::kRng19Rfl8Sig16Nir16).packet_bytes(128, 16));
  Packet p;
  p.data = other.data();
  p.size = other.size();
  EXPECT_EQ(dec.feed(p, *frames), PacketKind::kMalformed);
  EXPECT_EQ(dec.counters().at("ouster_packets_fit_RNG19_RFL8_SIG16_NIR16_128_beams_16_columns"), 1);
  const std::vector<uint8_t> imu(kImuPacketBytes);
  p.data = imu.data();
  p.size = imu.size();
  EXPECT_EQ(dec.feed(p, *frames), PacketKind::kInfo);
  DecoderOptions none;
  EXPECT_THROW(OusterDecoder{none}, Error);
}
