// The Helios decoder on hand-built packets (offsets, slot azimuths and times of the 16P and
// 5515 readings as decided in helios.cpp), the model detection rule, DIFOP angles against the
// real capture's CSV, and RS-16 / Helios detection.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/sensors/robosense/helios.hpp"
#include "lidarnn/sensors/robosense/rs16.hpp"
#include "lidarnn/sensors/robosense/rs_common.hpp"
#include "packet_util.hpp"
#include "test_data.hpp"

using namespace lidarnn;

namespace {

using lidarnn_test::Collect;
using lidarnn_test::put16;

constexpr int64_t kSec = 1483724884;  // the capture's (unsynchronised) clock
constexpr uint32_t kUs = 201573;

std::vector<uint8_t> msop(int az0, int step, uint16_t raw = 1000, uint8_t res_byte = 1) {
  std::vector<uint8_t> b(1248, 0);
  std::memcpy(b.data(), kHeliosMsopMagic, 4);
  b[17] = res_byte;
  for (int i = 0; i < 6; ++i) b[20 + i] = static_cast<uint8_t>(kSec >> (8 * (5 - i)));
  for (int i = 0; i < 4; ++i) b[26 + i] = static_cast<uint8_t>(kUs >> (8 * (3 - i)));
  lidarnn_test::fill_robosense_blocks(b, az0, step, raw);
  b[1247] = 0xFF;
  return b;
}

void put_angle(std::vector<uint8_t>& b, size_t off, double deg) {
  const long v = std::lround(deg * 100);
  b[off] = v < 0 ? 1 : 0;
  put16(b, off + 1, static_cast<int>(std::labs(v)));
}

std::vector<uint8_t> difop(int rpm, int mode, const std::vector<double>& v,
                           const std::vector<double>& h) {
  std::vector<uint8_t> b(1248, 0);
  std::memcpy(b.data(), robosense::kDifopMagic, 8);
  put16(b, 8, rpm);
  b[300] = static_cast<uint8_t>(mode);
  for (size_t c = 0; c < v.size(); ++c) put_angle(b, 468 + 3 * c, v[c]);
  for (size_t c = 0; c < h.size(); ++c) put_angle(b, 564 + 3 * c, h[c]);
  b[1246] = 0x0F;
  b[1247] = 0xF0;
  return b;
}

Packet pkt(const std::vector<uint8_t>& b, int64_t cap_ns = 7) {
  Packet p;
  p.data = b.data();
  p.size = b.size();
  p.capture_ns = cap_ns;
  return p;
}

}  // namespace

TEST(Helios, SharedTimeAndAngleFormats) {
  const auto b = msop(0, 20);
  EXPECT_EQ(robosense::unix_time_ns(b.data() + 20), kSec * 1000000000LL + int64_t{kUs} * 1000);
  const uint8_t bad_us[10] = {0, 0, 0, 0, 0, 1, 0x00, 0x0F, 0x42, 0x40};  // 1,000,000 us
  EXPECT_FALSE(robosense::unix_time_ns(bad_us));
  // 48-bit seconds beyond int64 nanoseconds: corrupt, not a time (UBSan found the overflow)
  const uint8_t huge[10] = {0x10, 0, 0, 0, 0, 0, 0, 0, 0, 0};
  EXPECT_FALSE(robosense::unix_time_ns(huge));
  const uint8_t neg[3] = {0x01, 0x01, 0x96}, pos[3] = {0x00, 0x05, 0xD6}, bad[3] = {0x02, 0, 1};
  EXPECT_EQ(robosense::signed_angle_units(neg), -406);  // the manual's example: -4.06 deg
  EXPECT_EQ(robosense::signed_angle_units(pos), 1494);
  EXPECT_FALSE(robosense::signed_angle_units(bad));
}

TEST(Helios, DetectionDoesNotConfuseRs16) {
  const SensorEntry h = helios16p_sensor_entry(), r = rs16_sensor_entry();
  const auto hb = msop(0, 20);
  std::vector<uint8_t> rb(1248, 0);
  std::memcpy(rb.data(), kRs16MsopMagic, 8);
  EXPECT_TRUE(h.detect(hb.data(), hb.size()));
  EXPECT_FALSE(r.detect(hb.data(), hb.size()));
  EXPECT_TRUE(r.detect(rb.data(), rb.size()));
  EXPECT_FALSE(h.detect(rb.data(), rb.size()));
  const auto d = difop(600, 4, {}, {});
  EXPECT_FALSE(h.detect(d.data(), d.size()));  // DIFOP does not name the model
  EXPECT_FALSE(h.detect(hb.data(), 1247));
  EXPECT_EQ(find_sensor("helios16p").name, std::string("helios16p"));
  // auto takes the first match: the model is decided with the calibration
  for (const auto& e : sensor_registry())
    if (e.detect(hb.data(), hb.size())) {
      EXPECT_EQ(e.name, std::string("helios"));
      break;
    }
}

TEST(Helios, DifopAnglesMatchCalibrationCsv) {
  LIDARNN_DATA_FILE(pcap, "robosense-helios16p/helios16p_5frames_DERIVED_from_rosbag.pcap");
  LIDARNN_DATA_FILE(csv, "robosense-helios16p/RobosenseHelios16P_calibration.csv");
  // the only DIFOP: the 7788 record (pcap: 24-byte file header, 16-byte records, 42-byte headers)
  std::ifstream in(pcap, std::ios::binary);
  const std::vector<uint8_t> f((std::istreambuf_iterator<char>(in)), {});
  std::optional<HeliosDifop> d;
  for (size_t off = 24; off + 16 <= f.size();) {
    uint32_t incl;
    std::memcpy(&incl, f.data() + off + 8, 4);
    const uint8_t* rec = f.data() + off + 16;
    if (((rec[36] << 8) | rec[37]) == 7788) d = parse_helios_difop(rec + 42, incl - 42);
    off += 16 + incl;
  }
  ASSERT_TRUE(d);
  EXPECT_EQ(d->rpm, 600);
  EXPECT_EQ(d->return_mode_byte, 0x04);
  ASSERT_TRUE(d->vertical_deg && d->horizontal_deg);
  EXPECT_FALSE(d->bad_sign_byte[0] || d->bad_sign_byte[1]);
  EXPECT_TRUE(helios_difop_is_32_beam(*d));  // the unit is a 5515
  EXPECT_DOUBLE_EQ((*d->vertical_deg)[31], -53.7);
  const Calibration file = read_angle_csv(csv, 16);
  for (int c = 0; c < 16; ++c) {  // both in 0.01 deg: exact
    EXPECT_EQ(std::lround((*d->vertical_deg)[c] * 100), std::lround(file.vertical_deg[c] * 100))
        << c;
    EXPECT_EQ(std::lround((*d->horizontal_deg)[c] * 100), std::lround(file.horizontal_deg[c] * 100))
        << c;
  }
  EXPECT_DOUBLE_EQ((*d->vertical_deg)[0], 14.94);
  EXPECT_DOUBLE_EQ((*d->horizontal_deg)[0], -4.05);
}

TEST(Helios, SingleReturnSlotsAzimuthsAndTimes) {
  HeliosDecoder dec({}, HeliosModel::k16P);
  Collect sink;
  std::vector<double> v(16, 0.0), h(16, 0.0);
  for (int c = 0; c < 16; ++c) v[c] = -15 + 2 * c;
  EXPECT_EQ(dec.feed(pkt(difop(600, 0x04, v, h)), sink), PacketKind::kInfo);
  ASSERT_TRUE(dec.calibrated());
  EXPECT_EQ(dec.return_mode(), "strongest");
  EXPECT_EQ(dec.column_step_cdeg(), 10);  // 0.1 deg: 3600 columns
  EXPECT_EQ(dec.calibration()->distance_resolution_m, 0.0025);
  EXPECT_NEAR(dec.calibration()->rx_m, 0.03498, 1e-12);
  const auto b = msop(35990, 20);
  EXPECT_EQ(dec.feed(pkt(b), sink), PacketKind::kData);
  ASSERT_EQ(sink.firings.size(), 24u);
  const int64_t t0 = kSec * 1000000000LL + int64_t{kUs} * 1000;
  for (int k = 0; k < 12; ++k) {
    for (int f = 0; f < 2; ++f) {
      const Firing& fi = sink.firings[2 * k + f];
      EXPECT_EQ(fi.returns, 1);
      EXPECT_EQ(fi.stamp_ns, t0 + k * 55560 + f * 27680);  // firing 2 = slot 16 at 27.68 us
      for (int c = 0; c < 16; ++c) {
        const int s = 16 * f + c;
        EXPECT_EQ(fi.dt_ns[c], c * 1730);
        EXPECT_EQ(fi.raw[0][c], 1000 + s);
        EXPECT_EQ(fi.intensity[0][c], s * 3);
        // A_b + trunc(20 * 1.73 s / 55.56), wrapped; the last block uses the nominal 20
        EXPECT_EQ(fi.slot_azimuth_cdeg[c], (35990 + 20 * k + 20 * 173 * s / 5556) % 36000)
            << k << " " << s;
      }
    }
  }
  EXPECT_EQ(sink.firings[1].slot_azimuth_cdeg[0], 35999);  // firing 2: trunc(9.96) after firing 1
}

TEST(Helios, DualHalvesResolutionGateAndBadBytes) {
  HeliosDecoder dec({}, HeliosModel::k16P);
  Collect sink;
  std::vector<double> v(16, 1.0), h(16, 0.0);
  dec.feed(pkt(difop(600, 0x00, v, h)), sink);
  EXPECT_EQ(dec.return_mode(), "dual");
  EXPECT_EQ(dec.firings_per_packet(), 12);
  auto b = msop(100, 10, 1000, /*res_byte=*/0);  // 0.5 cm units: rescaled to 0.25 cm
  put16(b, 42 + 4, 10);                          // 5 cm: below the 0.1 m gate
  b[42 + 100 * 5] = 0x00;                        // bad flag: blocks 5.. are dropped
  dec.feed(pkt(b), sink);
  ASSERT_EQ(sink.firings.size(), 5u);
  const Firing& f = sink.firings[1];
  EXPECT_EQ(f.returns, 2);
  EXPECT_EQ(f.stamp_ns - sink.firings[0].stamp_ns, 27780);
  for (int c = 0; c < 16; ++c) {
    EXPECT_EQ(f.raw[0][c], 2 * (1000 + c));       // 1st return: slots 0-15
    EXPECT_EQ(f.raw[1][c], 2 * (1000 + 16 + c));  // 2nd return: slots 16-31
    EXPECT_EQ(f.slot_azimuth_cdeg[c], 110 + 10 * 173 * c / 2778);
  }
  EXPECT_EQ(sink.firings[0].raw[0][0], 0);
  EXPECT_EQ(dec.counters().at("bad_block_flag"), 1);
  auto bad_time = msop(0, 10);
  bad_time[26] = 0xFF;  // us >= 1e6
  sink.firings.clear();
  dec.feed(pkt(bad_time, 123456789), sink);
  EXPECT_EQ(sink.firings[0].stamp_ns, 123456789);
  EXPECT_EQ(dec.counters().at("sensor_time_invalid_used_capture_time"), 1);
  auto short_pkt = msop(0, 10);
  short_pkt.resize(1000);
  EXPECT_EQ(dec.feed(pkt(short_pkt), sink), PacketKind::kMalformed);
}

TEST(Helios, WaitsForDifopAndEstimatesRate) {
  HeliosDecoder dec({}, HeliosModel::k16P);
  Collect sink;
  auto b = msop(0, 20);
  EXPECT_EQ(dec.feed(pkt(b), sink), PacketKind::kData);
  EXPECT_FALSE(dec.calibrated());
  EXPECT_TRUE(sink.firings.empty());  // the reader buffers it
  EXPECT_EQ(dec.rpm(), 600);          // 20 cdeg per 55.56 us block
  EXPECT_EQ(dec.column_step_cdeg(), 10);
  dec.use_default_calibration();
  EXPECT_EQ(dec.calibration()->source, "default");
  EXPECT_EQ(dec.counters().at("no_calibration_default_angles"), 1);
  EXPECT_EQ(dec.calibration()->vertical_deg.front(), -15);
}

namespace {
// The real unit's 32 vertical angles (DIFOP of the capture), +-4 deg horizontal offsets
const std::vector<double> k5515V = {14.94,  13.03,  10.92,  8.9,    6.96,   5.46,   3.98,   2.67,
                                    1.33,   0,      -1.33,  -2.67,  -3.96,  -5.23,  -6.63,  -8.01,
                                    -9.94,  -15.97, -12.9,  -18.98, -21.92, -27.87, -24.96, -30.95,
                                    -33.89, -37.09, -39.95, -43.11, -46.1,  -49.13, -51.9,  -53.7};
std::vector<double> alternating_h(int n) {
  std::vector<double> h(n);
  for (int c = 0; c < n; ++c) h[c] = c % 2 ? 3.6 : -4.0;
  return h;
}
std::string write_csv(const std::string& name, int rows) {
  const std::string path = testing::TempDir() + name;
  std::ofstream out(path);
  for (int c = 0; c < rows; ++c)
    out << (c < 32 ? k5515V[c] : 0.5 * c) << "," << (c % 2 ? 3.6 : -4) << "\n";
  return path;
}
bool rule(const std::vector<double>& v, const std::vector<double>& h) {
  const auto b = difop(600, 4, v, h);
  return helios_difop_is_32_beam(*parse_helios_difop(b.data(), b.size()));
}
}  // namespace

TEST(Helios, DetectionRule32Beams) {
  EXPECT_TRUE(rule(k5515V, alternating_h(32)));
  const std::vector<double> first16(k5515V.begin(), k5515V.begin() + 16);
  EXPECT_FALSE(rule(first16, alternating_h(16)));  // blank second half
  std::vector<double> copy = first16;
  copy.insert(copy.end(), first16.begin(), first16.end());
  EXPECT_FALSE(rule(copy, alternating_h(32)));  // second firing of the same 16
  std::vector<double> narrow(32);               // 32 distinct, but a 16P's 30 deg
  for (int c = 0; c < 32; ++c) narrow[c] = -15 + 30.0 * c / 31;
  EXPECT_FALSE(rule(narrow, alternating_h(32)));
  auto bad = difop(600, 4, k5515V, alternating_h(32));
  bad[468 + 3 * 20] = 0x02;  // a bad sign byte in records 16-31
  EXPECT_FALSE(helios_difop_is_32_beam(*parse_helios_difop(bad.data(), bad.size())));
}

TEST(Helios, AutoModelFromDifopFileOrDefault) {
  Collect sink;
  HeliosDecoder a({}, HeliosModel::kAuto);
  EXPECT_EQ(a.model(), "helios");  // undecided until calibrated
  a.feed(pkt(difop(600, 4, k5515V, alternating_h(32))), sink);
  EXPECT_TRUE(a.calibrated());
  EXPECT_EQ(a.model(), "helios5515");
  EXPECT_EQ(a.channels(), 32);
  EXPECT_EQ(a.calibration()->channels(), 32);
  EXPECT_DOUBLE_EQ(a.calibration()->vertical_deg[31], -53.7);

  HeliosDecoder b({}, HeliosModel::kAuto);
  std::vector<double> v16(16);
  for (int c = 0; c < 16; ++c) v16[c] = -15 + 2 * c;
  b.feed(pkt(difop(600, 4, v16, alternating_h(16))), sink);
  EXPECT_EQ(b.model(), "helios16p");
  EXPECT_EQ(b.channels(), 16);

  HeliosDecoder forced({}, HeliosModel::k16P);  // nebula's reading of a 5515
  forced.feed(pkt(difop(600, 4, k5515V, alternating_h(32))), sink);
  EXPECT_EQ(forced.model(), "helios16p");
  EXPECT_EQ(forced.calibration()->channels(), 16);
  EXPECT_EQ(forced.counters().at("difop_says_32_beams"), 1);

  DecoderOptions o;
  o.calibration_file = write_csv("h32.csv", 32);
  EXPECT_EQ(HeliosDecoder(o, HeliosModel::kAuto).model(), "helios5515");
  o.calibration_file = write_csv("h16.csv", 16);
  EXPECT_EQ(HeliosDecoder(o, HeliosModel::kAuto).model(), "helios16p");
  EXPECT_THROW(HeliosDecoder(o, HeliosModel::k5515), Error);
  o.calibration_file = write_csv("h20.csv", 20);
  EXPECT_THROW(HeliosDecoder(o, HeliosModel::kAuto), Error);

  HeliosDecoder none({}, HeliosModel::kAuto);
  none.use_default_calibration();
  EXPECT_EQ(none.model(), "helios16p");
  EXPECT_EQ(none.counters().at("helios_model_unknown_assumed_16p"), 1);
}

TEST(Helios, Beams32SlotsAzimuthsAndTimes) {
  HeliosDecoder dec({}, HeliosModel::k5515);
  Collect sink;
  dec.feed(pkt(difop(600, 0x04, k5515V, alternating_h(32))), sink);
  EXPECT_EQ(dec.column_step_cdeg(), 20);  // one firing a block: 1800 columns
  EXPECT_EQ(dec.firings_per_packet(), 12);
  EXPECT_NEAR(dec.calibration()->rx_m, 0.03498, 1e-12);
  dec.feed(pkt(msop(35990, 20)), sink);
  ASSERT_EQ(sink.firings.size(), 12u);
  const int64_t t0 = kSec * 1000000000LL + int64_t{kUs} * 1000;
  for (int k = 0; k < 12; ++k) {
    const Firing& fi = sink.firings[k];
    EXPECT_EQ(fi.channels, 32);
    EXPECT_EQ(fi.stamp_ns, t0 + k * 55560);
    for (int s = 0; s < 32; ++s) {
      EXPECT_EQ(fi.dt_ns[s], s * 1730);  // slot s = laser s at 1.73 us * s
      EXPECT_EQ(fi.raw[0][s], 1000 + s);
      EXPECT_EQ(fi.intensity[0][s], s * 3);
      EXPECT_EQ(fi.slot_azimuth_cdeg[s], (35990 + 20 * k + 20 * 173 * s / 5556) % 36000)
          << k << " " << s;
    }
  }
  EXPECT_EQ(sink.firings[0].slot_azimuth_cdeg[31], 9);  // 35990 + trunc(19.3), wrapped
}

TEST(Helios, Beams32DualPairsBlocks) {
  HeliosDecoder dec({}, HeliosModel::k5515);
  Collect sink;
  dec.feed(pkt(difop(600, 0x00, k5515V, alternating_h(32))), sink);
  EXPECT_EQ(dec.firings_per_packet(), 6);
  EXPECT_EQ(dec.column_step_cdeg(), 20);
  auto b = msop(100, 0);
  for (int k = 0; k < 12; ++k) {
    put16(b, 42 + 100 * k + 2, 100 + 20 * (k / 2));  // pairs share the azimuth
    for (int s = 0; s < 32; ++s) put16(b, 42 + 100 * k + 4 + 3 * s, 1000 * (k % 2 + 1) + s);
  }
  dec.feed(pkt(b), sink);
  ASSERT_EQ(sink.firings.size(), 6u);
  for (int k = 0; k < 6; ++k) {
    const Firing& fi = sink.firings[k];
    EXPECT_EQ(fi.returns, 2);
    EXPECT_EQ(fi.stamp_ns - sink.firings[0].stamp_ns, k * 55560);
    for (int s = 0; s < 32; ++s) {
      EXPECT_EQ(fi.raw[0][s], 1000 + s);  // block 2k
      EXPECT_EQ(fi.raw[1][s], 2000 + s);  // block 2k + 1
      EXPECT_EQ(fi.slot_azimuth_cdeg[s], 100 + 20 * k + 20 * 173 * s / 5556);
    }
  }
  EXPECT_EQ(dec.counters().count("dual_pair_azimuth_differs"), 0u);
  put16(b, 42 + 100 * 3 + 2, 999);
  dec.feed(pkt(b), sink);
  EXPECT_EQ(dec.counters().at("dual_pair_azimuth_differs"), 1);
}
