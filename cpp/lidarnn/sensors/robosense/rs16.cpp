#include "lidarnn/sensors/robosense/rs16.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "lidarnn/sensors/robosense/rs_common.hpp"

namespace lidarnn {

using namespace robosense;

const std::array<double, 16> kRs16DefaultVerticalDeg = {-15, -13, -11, -9, -7, -5, -3, -1,
                                                        15,  13,  11,  9,  7,  5,  3,  1};

namespace {

constexpr int64_t kFiringNs = 55500;    // one firing sequence (spec §2.5)
constexpr int64_t kChannelNs = 2800;    // laser to laser
constexpr double kDefaultRx = 0.03825;  // lens centre off the axis (rs_driver, spec §4)

bool is_msop(const uint8_t* d, size_t n) {
  return n >= sizeof kRs16MsopMagic && std::memcmp(d, kRs16MsopMagic, sizeof kRs16MsopMagic) == 0;
}

}  // namespace

std::optional<Rs16Difop> parse_rs16_difop(const uint8_t* d, size_t n) {
  if (!is_difop(d, n)) return std::nullopt;
  Rs16Difop out;
  out.rpm = be16(d + 8);
  out.fov_start_cdeg = be16(d + 32);
  out.fov_end_cdeg = be16(d + 34);
  out.return_mode_byte = d[300];
  const uint8_t* top = d + 41;  // ros_rslidar's firmware patterns meaning 1 cm units
  static const uint8_t k1cm[4][3] = {
      {0, 0, 0}, {0xFF, 0xFF, 0xFF}, {0x55, 0xAA, 0x5A}, {0xE9, 0x01, 0x00}};
  for (const auto& pat : k1cm) out.one_cm_firmware |= std::memcmp(top, pat, 3) == 0;
  const uint8_t* va = d + 1165;
  const bool all00 = std::all_of(va, va + 48, [](uint8_t b) { return b == 0x00; });
  const bool allff = std::all_of(va, va + 48, [](uint8_t b) { return b == 0xFF; });
  if (!all00 && !allff) {
    std::vector<double> v(16);
    // 24-bit magnitudes in 1e-4 deg, no sign: channels 0-7 point down (spec §3.2)
    for (int c = 0; c < 16; ++c) v[c] = (c < 8 ? -1.0 : 1.0) * be24(va + 3 * c) * 1e-4;
    out.vertical_deg = std::move(v);
  }
  return out;
}

Rs16Decoder::Rs16Decoder(const DecoderOptions& opt)
    : opt_(opt), cal_(std::make_shared<Calibration>()) {
  cal_->vertical_deg.assign(kRs16DefaultVerticalDeg.begin(), kRs16DefaultVerticalDeg.end());
  cal_->horizontal_deg.assign(16, 0.0);  // the RS-16 has none (spec §3.2)
  cal_->distance_resolution_m = opt.distance_resolution_m > 0 ? opt.distance_resolution_m : 0.005;
  cal_->rx_m = opt.rx_m.value_or(kDefaultRx);
  if (!opt.calibration_file.empty()) {
    Calibration file = read_angle_csv(opt.calibration_file, 16);
    cal_->vertical_deg = file.vertical_deg;
    cal_->source = file.source;
    calibrated_ = !opt.resolution_from_difop;  // else wait for DIFOP's firmware bytes
  }
  min_range_m_ = opt.min_range_m > 0 ? opt.min_range_m : 0.4;  // rs_driver RS-16 gate
  max_range_m_ = opt.max_range_m > 0 ? opt.max_range_m : 230.0;
  const double res = cal_->distance_resolution_m;
  raw_min_ = static_cast<uint16_t>(std::clamp(std::ceil(min_range_m_ / res - 1e-9), 1.0, 65535.0));
  raw_max_ = static_cast<uint16_t>(std::clamp(std::floor(max_range_m_ / res + 1e-9), 1.0, 65535.0));
}

void Rs16Decoder::use_default_calibration() {
  if (calibrated_) return;
  calibrated_ = true;
  cal_->source = "default";
  warn("no_calibration_default_angles");
}

bool Rs16Decoder::dual() const {
  if (mode_byte_ >= 0) return mode_byte_ == 0;
  // No DIFOP yet: dual-return packets come twice as often (0.666 ms vs 1.332 ms).
  return rate_.has_period() && rate_.median_period_ns() < 1000000;
}

double Rs16Decoder::rpm() const {
  if (difop_rpm_ > 0) return difop_rpm_;
  return rate_.rpm(dual() ? 55.5 : 111.0);  // a dual block is one firing, a single one two
}

int Rs16Decoder::column_step_cdeg() const { return nominal_firing_step_cdeg(rpm(), 55.5); }

std::string Rs16Decoder::return_mode() const {
  switch (mode_byte_) {
    case 0:
      return "dual";
    case 1:
      return "strongest";
    case 2:
      return "last";
    default:
      return dual() ? "dual" : "single";
  }
}

void Rs16Decoder::on_difop(const Rs16Difop& d) {
  if (!have_difop_) {
    have_difop_ = true;
    if (d.rpm >= 60 && d.rpm <= 1800)
      difop_rpm_ = d.rpm;
    else
      warn("difop_bad_rpm");
    if (d.return_mode_byte >= 0 && d.return_mode_byte <= 2)
      mode_byte_ = d.return_mode_byte;
    else
      warn("difop_bad_return_mode");
    if (opt_.resolution_from_difop && opt_.distance_resolution_m <= 0 && d.one_cm_firmware) {
      // Only before any point is decoded with the old unit: packets are buffered until now.
      cal_->distance_resolution_m = 0.01;
      raw_min_ = static_cast<uint16_t>(std::ceil(min_range_m_ / 0.01 - 1e-9));
      raw_max_ = static_cast<uint16_t>(std::min(65535.0, std::floor(max_range_m_ / 0.01 + 1e-9)));
    }
  }
  if (!d.vertical_deg) {
    if (!calibrated_) warn("difop_without_angles");
    return;
  }
  const auto& v = *d.vertical_deg;
  if (std::any_of(v.begin(), v.end(), [](double a) { return std::abs(a) > 90.0; })) {
    warn("difop_bad_angles");
    return;
  }
  if (!calibrated_) {
    cal_->vertical_deg = v;
    cal_->source = "difop";
    calibrated_ = true;
    angles_from_difop_ = true;
    return;
  }
  // Calibration is read once (the paper keeps it in BRAM); later differences are only counted.
  double diff = 0;
  for (int c = 0; c < 16; ++c) diff = std::max(diff, std::abs(v[c] - cal_->vertical_deg[c]));
  if (diff > 0.01) warn(angles_from_difop_ ? "difop_changed" : "difop_differs_from_file");
}

PacketKind Rs16Decoder::feed(const Packet& pkt, FiringSink& sink) {
  if (auto d = parse_rs16_difop(pkt.data, pkt.size)) {
    on_difop(*d);
    return PacketKind::kInfo;
  }
  if (!is_msop(pkt.data, pkt.size)) return PacketKind::kForeign;
  if (pkt.size != kPacketBytes) {
    warn("msop_bad_length");
    return PacketKind::kMalformed;
  }
  bool fell_back = false;
  const int64_t stamp_ns = packet_stamp_ns(ymd_time_ns(pkt.data + 20), pkt.capture_ns,
                                           opt_.time_source == "capture", fell_back);
  if (fell_back) warn("sensor_time_invalid_used_capture_time");
  if (!calibrated_) {
    rate_.observe(pkt.data, stamp_ns);
    return PacketKind::kData;
  }
  decode_msop(pkt, stamp_ns, sink);
  return PacketKind::kData;
}

void Rs16Decoder::decode_msop(const Packet& pkt, int64_t stamp_ns, FiringSink& sink) {
  const bool is_dual = dual();
  const int step = column_step_cdeg();
  const int default_span = is_dual ? step : 2 * step;
  int az[kBlocks];
  int nblocks = 0;
  for (; nblocks < kBlocks; ++nblocks) {
    const uint8_t* p = pkt.data + kHeaderBytes + kBlockBytes * nblocks;
    if (p[0] != 0xFF || p[1] != 0xEE) {
      warn("bad_block_flag");  // rs_driver stops at a bad flag; the blocks before it are good
      break;
    }
    az[nblocks] = be16(p + 2);
    if (az[nblocks] >= 36000) {
      warn("bad_block_azimuth");
      break;
    }
  }
  auto gate = [this](uint16_t raw) -> uint16_t {
    return raw < raw_min_ || raw > raw_max_ ? 0 : raw;
  };
  for (int b = 0; b < nblocks; ++b) {
    int span = b + 1 < nblocks ? (az[b + 1] - az[b] + 36000) % 36000 : default_span;
    if (span > kMaxBlockStepCdeg) span = default_span;
    const uint8_t* slots = pkt.data + kHeaderBytes + kBlockBytes * b + 4;
    const int firings = is_dual ? 1 : 2;
    for (int f = 0; f < firings; ++f) {
      Firing& fi = firing_[f];
      fi.channels = 16;
      fi.returns = is_dual ? 2 : 1;
      fi.stamp_ns = stamp_ns + (is_dual ? b : 2 * b + f) * kFiringNs;
      // slot azimuth = A_b + trunc(span * frac(slot)), frac in exact integer form (spec §2.6):
      // single (555 f + 28 c) / 1110, dual 28 c / 555
      for (int c = 0; c < 16; ++c) {
        const int off = is_dual ? span * 28 * c / 555 : span * (555 * f + 28 * c) / 1110;
        fi.slot_azimuth_cdeg[c] = static_cast<uint16_t>((az[b] + off) % 36000);
        fi.dt_ns[c] = static_cast<int32_t>(c * kChannelNs);
        for (int r = 0; r < fi.returns; ++r) {
          const uint8_t* s = slots + 3 * (is_dual ? 16 * r + c : 16 * f + c);
          fi.raw[r][c] = gate(be16(s));
          fi.intensity[r][c] = s[2];
        }
      }
      fi.azimuth_cdeg = fi.slot_azimuth_cdeg[0];
      sink.on_firing(fi);
    }
  }
}

SensorEntry rs16_sensor_entry() {
  return {"rs16",
          "RoboSense RS-16 (RS-LiDAR-16), MSOP 6699 + DIFOP 7788",
          6699,
          7788,
          [](const uint8_t* d, size_t n) { return n == kPacketBytes && is_msop(d, n); },
          [](const DecoderOptions& o) -> std::unique_ptr<Decoder> {
            return std::make_unique<Rs16Decoder>(o);
          }};
}

}  // namespace lidarnn
