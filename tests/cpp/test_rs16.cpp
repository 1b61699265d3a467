// The RS-16 decoder on hand-built packets: byte offsets, azimuth interpolation, timing, DIFOP
// angles and the vendor's angle.csv, checked against the spec's numbers (not the simulator).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <vector>

#include "lidarnn/convert/convert.hpp"
#include "lidarnn/error.hpp"
#include "lidarnn/sensors/robosense/rs16.hpp"
#include "lidarnn/sensors/robosense/rs_common.hpp"
#include "packet_util.hpp"
#include "test_data.hpp"

using namespace lidarnn;

namespace {

using lidarnn_test::Collect;
using lidarnn_test::put16;

// MSOP per spec §2.1: 2023-08-03 11:02:46.123456 UTC, blocks at azimuth az0 + step*b
std::vector<uint8_t> msop(int az0, int step, uint16_t raw = 1000) {
  std::vector<uint8_t> b(1248, 0);
  const uint8_t id[8] = {0x55, 0xAA, 0x05, 0x0A, 0x5A, 0xA5, 0x50, 0xA0};
  std::memcpy(b.data(), id, 8);
  const uint8_t ymd[6] = {23, 8, 3, 11, 2, 46};
  std::memcpy(b.data() + 20, ymd, 6);
  put16(b, 26, 123);
  put16(b, 28, 456);
  b[30] = 0x01;
  lidarnn_test::fill_robosense_blocks(b, az0, step, raw);
  b[1246] = 0x00;
  b[1247] = 0xFF;
  return b;
}

std::vector<uint8_t> difop(int rpm, int mode, const double* vert_deg) {
  std::vector<uint8_t> b(1248, 0);
  const uint8_t id[8] = {0xA5, 0xFF, 0x00, 0x5A, 0x11, 0x11, 0x55, 0x55};
  std::memcpy(b.data(), id, 8);
  put16(b, 8, rpm);
  put16(b, 34, 36000);
  b[41] = 0x06;  // TOP_FRM not one of the 1 cm patterns
  b[300] = static_cast<uint8_t>(mode);
  for (int c = 0; c < 16; ++c) {
    const long v = std::lround(std::abs(vert_deg[c]) * 10000);
    b[1165 + 3 * c] = static_cast<uint8_t>(v >> 16);
    b[1166 + 3 * c] = static_cast<uint8_t>(v >> 8);
    b[1167 + 3 * c] = static_cast<uint8_t>(v);
  }
  b[1246] = 0x0F;
  b[1247] = 0xF0;
  return b;
}

Packet pkt(const std::vector<uint8_t>& b, int64_t capture_ns = 5) {
  Packet p;
  p.data = b.data();
  p.size = b.size();
  p.capture_ns = capture_ns;
  return p;
}

const double kFactory[16] = {-14.9994, -12.9766, -10.9894, -8.9750, -6.9734, -4.9900,
                             -2.9946,  -0.9918,  14.9860,  12.9630, 10.9756, 8.9960,
                             6.9945,   5.0113,   2.9803,   1.0133};

}  // namespace

TEST(Rs16, YmdTimestampIsUtc) {
  const auto b = msop(0, 40);
  // 2023-08-03T11:02:46Z = 1691060566 s (independent: date -u -d @1691060566)
  EXPECT_EQ(robosense::ymd_time_ns(b.data() + 20).value(), 1691060566123456000LL);
  std::vector<uint8_t> bad = b;
  bad[21] = 13;  // month 13
  EXPECT_FALSE(robosense::ymd_time_ns(bad.data() + 20).has_value());
}

TEST(Rs16, TemperaturePacking) {
  const uint8_t pos[2] = {static_cast<uint8_t>((568 % 32) << 3), static_cast<uint8_t>(568 / 32)};
  EXPECT_DOUBLE_EQ(robosense::temperature_c(pos), 35.5);  // 35.5 * 16 = 568
  const uint8_t neg[2] = {static_cast<uint8_t>((80 % 32) << 3),
                          static_cast<uint8_t>(0x80 | 80 / 32)};
  EXPECT_DOUBLE_EQ(robosense::temperature_c(neg), -5.0);
}

TEST(Rs16, DifopVerticalAnglesNoSignByte) {
  const auto d = difop(600, 1, kFactory);
  // the manual's example: 00 27 10 = 10000 = 1.0000 deg
  std::vector<uint8_t> e = d;
  e[1165 + 3 * 9] = 0x00;
  e[1166 + 3 * 9] = 0x27;
  e[1167 + 3 * 9] = 0x10;
  const auto p = parse_rs16_difop(e.data(), e.size());
  ASSERT_TRUE(p && p->vertical_deg);
  EXPECT_DOUBLE_EQ((*p->vertical_deg)[9], 1.0);
  EXPECT_DOUBLE_EQ((*p->vertical_deg)[0], -14.9994);
  EXPECT_DOUBLE_EQ((*p->vertical_deg)[15], 1.0133);
  EXPECT_EQ(p->rpm, 600);
  EXPECT_EQ(p->return_mode_byte, 1);
  EXPECT_FALSE(p->one_cm_firmware);
  std::vector<uint8_t> blank = d;
  std::memset(blank.data() + 1165, 0xFF, 48);
  EXPECT_FALSE(parse_rs16_difop(blank.data(), blank.size())->vertical_deg.has_value());
}

TEST(Rs16, VendorAngleCsv) {
  LIDARNN_DATA_FILE(path, "robosense-rs16-calibration/angle.csv");
  const Calibration c = read_angle_csv(path, 16);  // CRLF line ends in the vendor file
  for (int i = 0; i < 16; ++i) EXPECT_DOUBLE_EQ(c.vertical_deg[i], kFactory[i]) << i;
  const auto ring = c.ring_of_channel();
  // spec §4: ring = c for c <= 7, 23 - c for c >= 8
  for (int i = 0; i < 16; ++i) EXPECT_EQ(ring[i], i <= 7 ? i : 23 - i);
  EXPECT_THROW(read_angle_csv(path, 32), Error);
}

TEST(Rs16, SingleReturnSlotsAzimuthsAndTimes) {
  DecoderOptions o;
  Rs16Decoder dec(o);
  Collect sink;
  const auto d = difop(600, 1, kFactory);
  EXPECT_EQ(dec.feed(pkt(d), sink), PacketKind::kInfo);
  ASSERT_TRUE(dec.calibrated());
  EXPECT_EQ(dec.column_step_cdeg(), 20);
  const auto m = msop(35990, 40);  // wraps through 0 after the first block
  EXPECT_EQ(dec.feed(pkt(m), sink), PacketKind::kData);
  ASSERT_EQ(sink.firings.size(), 24u);
  const Firing& a = sink.firings[0];
  const Firing& b = sink.firings[1];
  EXPECT_EQ(a.azimuth_cdeg, 35990);
  EXPECT_EQ(b.azimuth_cdeg, (35990 + 20) % 36000);  // trunc(40 * 555 / 1110) = 20
  // channel 1 of firing A: trunc(40 * 28 / 1110) = 1; channel 15: trunc(40 * 420 / 1110) = 15
  EXPECT_EQ(a.slot_azimuth_cdeg[1], 35991);
  EXPECT_EQ(a.slot_azimuth_cdeg[15], (35990 + 15) % 36000);
  // firing B channel 15: trunc(40 * (555 + 420) / 1110) = 35
  EXPECT_EQ(b.slot_azimuth_cdeg[15], (35990 + 35) % 36000);
  // the last block uses 2 * D = 40
  EXPECT_EQ(sink.firings[23].azimuth_cdeg, (35990 + 11 * 40 + 20) % 36000);
  const int64_t t0 = 1691060566123456000LL;
  EXPECT_EQ(a.stamp_ns, t0);
  EXPECT_EQ(b.stamp_ns, t0 + 55500);
  EXPECT_EQ(sink.firings[2].stamp_ns, t0 + 111000);
  EXPECT_EQ(a.dt_ns[15], 42000);
  // distances: slot s holds 1000 + s; firing B = slots 16..31
  EXPECT_EQ(a.raw[0][3], 1003);
  EXPECT_EQ(b.raw[0][3], 1019);
  EXPECT_EQ(b.intensity[0][3], 19 * 3);
}

TEST(Rs16, DualReturnHalvesAreReturns) {
  Rs16Decoder dec({});
  Collect sink;
  const auto d = difop(600, 0, kFactory);
  dec.feed(pkt(d), sink);
  EXPECT_EQ(dec.return_mode(), "dual");
  const auto m = msop(100, 20);
  dec.feed(pkt(m), sink);
  ASSERT_EQ(sink.firings.size(), 12u);
  const Firing& f = sink.firings[1];
  EXPECT_EQ(f.returns, 2);
  EXPECT_EQ(f.raw[0][4], 1004);
  EXPECT_EQ(f.raw[1][4], 1020);
  EXPECT_EQ(f.stamp_ns - sink.firings[0].stamp_ns, 55500);
  EXPECT_EQ(f.slot_azimuth_cdeg[15], 120 + 20 * 28 * 15 / 555);  // trunc(15.13) = 15
}

TEST(Rs16, RangeGateZeroAndBadBlocks) {
  Rs16Decoder dec({});
  Collect sink;
  const auto d = difop(600, 1, kFactory);
  dec.feed(pkt(d), sink);
  auto m = msop(0, 40, 50);  // 50 * 5 mm = 0.25 m: below the 0.4 m gate
  m[42 + 4 + 3 * 31] = 0x00;
  m[42 + 5 + 3 * 31] = 100;  // slot 31 raw 100 = 0.5 m: kept
  m[42 + 100 * 5] = 0x00;    // block 5 flag broken: blocks 5..11 are dropped
  dec.feed(pkt(m), sink);
  ASSERT_EQ(sink.firings.size(), 10u);
  EXPECT_EQ(sink.firings[0].raw[0][0], 0);
  EXPECT_EQ(sink.firings[1].raw[0][15], 100);
  EXPECT_EQ(dec.counters().at("bad_block_flag"), 1);
  auto shortp = msop(0, 40);
  shortp.resize(1000);
  EXPECT_EQ(dec.feed(pkt(shortp), sink), PacketKind::kMalformed);
  std::vector<uint8_t> other(1248, 0x11);
  EXPECT_EQ(dec.feed(pkt(other), sink), PacketKind::kForeign);
}

TEST(Rs16, WithoutDifopEstimatesRateAndWaits) {
  Rs16Decoder dec({});
  Collect sink;
  EXPECT_FALSE(dec.calibrated());
  for (int i = 0; i < 4; ++i) {
    auto m = msop(1000 + 480 * i, 40);
    dec.feed(pkt(m, 1000000000LL + i * 1332000), sink);
  }
  EXPECT_TRUE(sink.firings.empty());  // waiting for calibration
  EXPECT_EQ(dec.rpm(), 600);
  EXPECT_EQ(dec.return_mode(), "single");
  dec.use_default_calibration();
  EXPECT_EQ(dec.calibration()->source, "default");
  EXPECT_EQ(dec.calibration()->vertical_deg[8], 15.0);
  EXPECT_EQ(dec.counters().at("no_calibration_default_angles"), 1);
}

TEST(Rs16, PointMatchesSpecFormula) {
  // x = r cos w cos a + RX cos a, y = -r cos w sin a - RX sin a, z = r sin w (spec §5.1)
  Calibration cal;
  cal.vertical_deg.assign(kFactory, kFactory + 16);
  cal.horizontal_deg.assign(16, 0);
  cal.rx_m = 0.03825;
  const ConversionTables t = ConversionTables::build(cal);
  const uint16_t raw = 2000;  // 10 m
  const uint8_t ch = 8;       // +14.986 deg
  const uint16_t az = 9000;   // 90 deg: clockwise, on -y
  float xyz[3];
  convert_float(t, &raw, &ch, &az, 1, xyz);
  const double w = 14.9860 * M_PI / 180;
  EXPECT_NEAR(xyz[0], 0.0, 1e-5);
  EXPECT_NEAR(xyz[1], -(10 * std::cos(w) + 0.03825), 1e-5);
  EXPECT_NEAR(xyz[2], 10 * std::sin(w), 1e-5);
}
