// RS-Helios decoder (16P and 5515). Decided from the real capture shared/data/robosense-helios16p
// (750 MSOP + 1 DIFOP, tier4/nebula), evidence in docs/sensors.md:
//
// * The unit is a 32-laser RS-Helios-5515, although the capture is labelled 16P: the DIFOP holds
//   32 distinct vertical angles (+14.94 .. -53.7 deg), the MSOP lidar-type byte 30 is 0x06;
//   slots 16-31 do not repeat lasers 0-15 (range profiles), and with their own DIFOP angles the
//   downward lasers see one floor plane. nebula (the reference clouds) reads it as a 16P.
//   sensor="auto" decides by the calibration: helios_difop_is_32_beam(), or a file of 16 / 32
//   rows; "helios16p" keeps the 16P reading (parity with nebula), "helios5515" forces 32.
// * Both: MSOP ID 55 AA 05 5A; range resolution byte 17 = 1 (0.25 cm; 0 = 0.5 cm, rescaled);
//   time 20-29 = 6-byte BE s + 4-byte BE us, the unit's own unsynchronised clock (2017) used as
//   is, a us field >= 1e6 falls back to capture time; DIFOP rpm at 8, return mode at 300 (0x00
//   dual, 0x04 / 0x05 / 0x06 single); angles at 468 / 564 (sign + BE u16 0.01 deg), theta =
//   alpha + h; RX = 0.03498 m; range gate 0.1-180 m (rs_driver).
// * Blocks are 55.56 us and 20 cdeg apart at 600 rpm (packets 666 us / 240 cdeg), slot s fires
//   at s * 1.73 us (0..53.63, inside one block): slot azimuth A_b + trunc(span * 1.73 s / 55.56).
//   5515: one firing of 32 lasers per block, column step = block step (20 cdeg, 1800 columns).
//   16P: two firings of 16 (the second at 27.68 us), column step 10 cdeg (3600 columns).
// * Dual return, no capture of either: 5515 as RoboSense's 32-laser units (RS-32, spec §9):
//   blocks 2k, 2k+1 share azimuth and time, returns 1 and 2; 16P: one 16-laser firing per
//   27.78 us block, slots 0-15 / 16-31 = 1st / 2nd return as the manual labels them.
#include "lidarnn/sensors/robosense/helios.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <set>

#include "lidarnn/error.hpp"
#include "lidarnn/sensors/robosense/rs_common.hpp"

namespace lidarnn {

using namespace robosense;

const std::array<double, 16> kHelios16pDefaultVerticalDeg = {-15, -13, -11, -9, -7, -5, -3, -1,
                                                             1,   3,   5,   7,  9,  11, 13, 15};

namespace {

// The real capture's unit (no datasheet table exists here): better defaults than zeros, as the
// +-4 deg horizontal offsets are the design.
constexpr double k5515DefaultVerticalDeg[32] = {
    14.94,  13.03,  10.92,  8.9,    6.96,   5.46,   3.98,   2.67,   1.33,   0,      -1.33,
    -2.67,  -3.96,  -5.23,  -6.63,  -8.01,  -9.94,  -15.97, -12.9,  -18.98, -21.92, -27.87,
    -24.96, -30.95, -33.89, -37.09, -39.95, -43.11, -46.1,  -49.13, -51.9,  -53.7};
constexpr double k5515DefaultHorizontalDeg[32] = {
    -4.05, 3.61,  -4,   3.58,  -3.97, 3.56,  -3.96, 3.55,  -3.95, 3.55,  -3.95,
    3.55,  -3.96, 3.56, -3.97, 3.57,  -3.99, 3.64,  -4.02, 3.68,  -4.17, 3.86,
    -4.24, 3.95,  -4.5, 4.12,  -4.74, 4.36,  -5.01, 4.59,  -5.3,  4.78};

constexpr int64_t kBlockNs = 55560;  // one block: 32 slots
constexpr int64_t kSlotNs = 1730;    // slot to slot (rs_driver's table)
constexpr double kBlockUs = 55.56;
constexpr double kFiring16pUs = 27.78;  // 16P: half a block
constexpr double kDefaultRx = 0.03498;  // lens centre off the axis (rs_driver, nebula)
constexpr double kDefaultResM = 0.0025;
constexpr double kMin32BeamSpanDeg = 35;

bool is_msop(const uint8_t* d, size_t n) {
  return n >= sizeof kHeliosMsopMagic &&
         std::memcmp(d, kHeliosMsopMagic, sizeof kHeliosMsopMagic) == 0;
}

// 16 records of (sign, BE u16 0.01 deg) into out; false if all 0x00 / all 0xFF (absent)
bool angles16(const uint8_t* p, double* out, bool& bad_sign) {
  const bool all00 = std::all_of(p, p + 48, [](uint8_t b) { return b == 0x00; });
  const bool allff = std::all_of(p, p + 48, [](uint8_t b) { return b == 0xFF; });
  if (all00 || allff) return false;
  for (int c = 0; c < 16; ++c) {
    const auto a = signed_angle_units(p + 3 * c);
    if (!a) bad_sign = true;
    out[c] = a.value_or(0) * 0.01;
  }
  return true;
}

std::optional<std::vector<double>> angles32(const uint8_t* p, bool* bad_sign) {
  std::vector<double> v(32, 0.0);
  if (!angles16(p, v.data(), bad_sign[0])) return std::nullopt;
  angles16(p + 48, v.data() + 16, bad_sign[1]);
  return v;
}

}  // namespace

std::optional<HeliosDifop> parse_helios_difop(const uint8_t* d, size_t n) {
  if (!is_difop(d, n)) return std::nullopt;
  HeliosDifop out;
  out.rpm = be16(d + 8);
  out.return_mode_byte = d[300];
  out.vertical_deg = angles32(d + 468, out.bad_sign_byte);
  out.horizontal_deg = angles32(d + 564, out.bad_sign_byte);
  return out;
}

bool helios_difop_is_32_beam(const HeliosDifop& d) {
  if (!d.vertical_deg || d.bad_sign_byte[0] || d.bad_sign_byte[1]) return false;
  const auto& v = *d.vertical_deg;
  std::set<long> distinct;
  for (double a : v) distinct.insert(std::lround(a * 100));
  const auto [lo, hi] = std::minmax_element(v.begin(), v.end());
  return distinct.size() == 32 && *hi - *lo > kMin32BeamSpanDeg;
}

HeliosDecoder::HeliosDecoder(const DecoderOptions& opt, HeliosModel model)
    : opt_(opt), model_(model), cal_(std::make_shared<Calibration>()) {
  if (is5515()) {
    cal_->vertical_deg.assign(std::begin(k5515DefaultVerticalDeg),
                              std::end(k5515DefaultVerticalDeg));
    cal_->horizontal_deg.assign(std::begin(k5515DefaultHorizontalDeg),
                                std::end(k5515DefaultHorizontalDeg));
  } else {
    cal_->vertical_deg.assign(kHelios16pDefaultVerticalDeg.begin(),
                              kHelios16pDefaultVerticalDeg.end());
    cal_->horizontal_deg.assign(16, 0.0);
  }
  fixed_resolution_ = opt.distance_resolution_m > 0;
  cal_->distance_resolution_m = fixed_resolution_ ? opt.distance_resolution_m : kDefaultResM;
  cal_->rx_m = opt.rx_m.value_or(kDefaultRx);
  if (!opt.calibration_file.empty()) {
    const int rows = model == HeliosModel::kAuto ? 0 : channels();
    Calibration file = read_angle_csv(opt.calibration_file, rows);
    if (model_ == HeliosModel::kAuto) {
      if (file.channels() == 16)
        model_ = HeliosModel::k16P;
      else if (file.channels() == 32)
        model_ = HeliosModel::k5515;
      else
        throw Error(opt.calibration_file + ": " + std::to_string(file.channels()) +
                    " angles, expected 16 (Helios-16P) or 32 (Helios-5515)");
    }
    cal_->vertical_deg = file.vertical_deg;
    cal_->horizontal_deg = file.horizontal_deg;
    cal_->source = file.source;
    calibrated_ = true;
  }
  min_range_m_ = opt.min_range_m > 0 ? opt.min_range_m : 0.1;  // rs_driver's Helios gate
  max_range_m_ = opt.max_range_m > 0 ? opt.max_range_m : 180.0;
}

std::string HeliosDecoder::model() const {
  switch (model_) {
    case HeliosModel::k16P:
      return "helios16p";
    case HeliosModel::k5515:
      return "helios5515";
    default:
      return "helios";
  }
}

void HeliosDecoder::use_default_calibration() {
  if (calibrated_) return;
  if (model_ == HeliosModel::kAuto) {
    model_ = HeliosModel::k16P;  // nothing says 32 lasers: the default angles are the 16P's
    warn("helios_model_unknown_assumed_16p");
  }
  calibrated_ = true;
  cal_->source = "default";
  warn("no_calibration_default_angles");
}

bool HeliosDecoder::dual() const {
  if (mode_byte_ >= 0) return mode_byte_ == 0;
  // No DIFOP yet: dual-return packets come twice as often (333 us vs 667 us).
  return rate_.has_period() && rate_.median_period_ns() < 500000;
}

double HeliosDecoder::rpm() const {
  if (difop_rpm_ > 0) return difop_rpm_;
  // the estimator keeps only advancing steps: one per 55.56 us, except the 16P dual's half blocks
  return rate_.rpm(dual() && !is5515() ? kFiring16pUs : kBlockUs);
}

int HeliosDecoder::column_step_cdeg() const {
  return nominal_firing_step_cdeg(rpm(), is5515() ? kBlockUs : kFiring16pUs);
}

std::string HeliosDecoder::return_mode() const {
  switch (mode_byte_) {
    case 0x00:
      return "dual";
    case 0x04:
      return "strongest";
    case 0x05:
      return "last";
    case 0x06:
      return "first";
    default:
      return dual() ? "dual" : "single";
  }
}

void HeliosDecoder::on_difop(const HeliosDifop& d) {
  if (!have_difop_) {
    have_difop_ = true;
    if (d.rpm >= 60 && d.rpm <= 1800)
      difop_rpm_ = d.rpm;
    else
      warn("difop_bad_rpm");
    const int m = d.return_mode_byte;
    if (m == 0x00 || m == 0x04 || m == 0x05 || m == 0x06)
      mode_byte_ = m;
    else
      warn("difop_bad_return_mode");
  }
  if (!d.vertical_deg) {
    if (!calibrated_) warn("difop_without_angles");
    return;
  }
  const bool beams32 = helios_difop_is_32_beam(d);
  if (model_ == HeliosModel::k16P && beams32) warn("difop_says_32_beams");
  const bool use32 = model_ == HeliosModel::k5515 || (model_ == HeliosModel::kAuto && beams32);
  const size_t n = use32 ? 32 : 16;
  const std::vector<double> v(d.vertical_deg->begin(), d.vertical_deg->begin() + n);
  std::vector<double> h(n, 0.0);
  if (d.horizontal_deg) h.assign(d.horizontal_deg->begin(), d.horizontal_deg->begin() + n);
  auto out_of_range = [](const std::vector<double>& a, double lim) {
    return std::any_of(a.begin(), a.end(), [&](double x) { return std::abs(x) > lim; });
  };
  if (d.bad_sign_byte[0] || (use32 && d.bad_sign_byte[1]) || out_of_range(v, 90.0) ||
      out_of_range(h, 180.0)) {
    warn("difop_bad_angles");
    return;
  }
  if (!calibrated_) {
    if (model_ == HeliosModel::kAuto) model_ = use32 ? HeliosModel::k5515 : HeliosModel::k16P;
    cal_->vertical_deg = v;
    cal_->horizontal_deg = h;
    cal_->source = "difop";
    calibrated_ = true;
    angles_from_difop_ = true;
    return;
  }
  // Calibration is read once; later differences are only counted.
  double diff = 0;
  for (size_t c = 0; c < std::min(n, cal_->vertical_deg.size()); ++c)
    diff = std::max(
        {diff, std::abs(v[c] - cal_->vertical_deg[c]), std::abs(h[c] - cal_->horizontal_deg[c])});
  if (diff > 0.01 + 1e-9) warn(angles_from_difop_ ? "difop_changed" : "difop_differs_from_file");
}

PacketKind HeliosDecoder::feed(const Packet& pkt, FiringSink& sink) {
  if (auto d = parse_helios_difop(pkt.data, pkt.size)) {
    on_difop(*d);
    return PacketKind::kInfo;
  }
  if (!is_msop(pkt.data, pkt.size)) return PacketKind::kForeign;
  if (pkt.size != kPacketBytes) {
    warn("msop_bad_length");
    return PacketKind::kMalformed;
  }
  bool fell_back = false;
  const int64_t stamp_ns = packet_stamp_ns(unix_time_ns(pkt.data + 20), pkt.capture_ns,
                                           opt_.time_source == "capture", fell_back);
  if (fell_back) warn("sensor_time_invalid_used_capture_time");
  if (!calibrated_) {
    rate_.observe(pkt.data, stamp_ns);
    return PacketKind::kData;
  }
  decode_msop(pkt, stamp_ns, sink);
  return PacketKind::kData;
}

void HeliosDecoder::decode_msop(const Packet& pkt, int64_t stamp_ns, FiringSink& sink) {
  const bool is_dual = dual();
  const int n = channels();
  const int step = column_step_cdeg();
  // raw distances in the calibration's unit (0.25 cm unless overridden)
  uint32_t scale = 1;
  if (!fixed_resolution_) {
    const uint8_t res = pkt.data[17];
    if (res == 0)
      scale = 2;  // 0.5 cm packet
    else if (res != 1)
      warn("bad_range_resolution");  // read as 0.25 cm, the capture's value
  }
  const double unit_m = cal_->distance_resolution_m;
  const double lo = std::ceil(min_range_m_ / unit_m - 1e-9),
               hi = std::floor(max_range_m_ / unit_m + 1e-9);
  auto gate = [&](uint16_t raw) -> uint16_t {
    const double r = static_cast<double>(raw) * scale;
    if (r < std::max(lo, 1.0) || r > hi) return 0;
    if (r > 65535) {
      warn("range_beyond_raw_unit");
      return 0;
    }
    return static_cast<uint16_t>(r);
  };
  int az[kBlocks];
  int nblocks = 0;
  for (; nblocks < kBlocks; ++nblocks) {
    const uint8_t* p = pkt.data + kHeaderBytes + kBlockBytes * nblocks;
    if (p[0] != 0xFF || p[1] != 0xEE) {
      warn("bad_block_flag");  // as rs_driver: the blocks before it are good
      break;
    }
    az[nblocks] = be16(p + 2);
    if (az[nblocks] >= 36000) {
      warn("bad_block_azimuth");
      break;
    }
  }
  // A group is what one time step covers: 5515 dual = a block pair (return 1, return 2), 16P
  // dual = one 27.78 us block, else one 55.56 us block (16P single: two firings of 16).
  const bool pairs = is5515() && is_dual, halves = !is5515() && is_dual;
  const int stride = pairs ? 2 : 1;
  const int firings = is5515() || is_dual ? 1 : 2;
  const int64_t group_ns = halves ? kBlockNs / 2 : kBlockNs;
  const int group_cdeg = firings * step;  // nominal, for the last group or a blind-zone jump
  for (int b = 0; b + stride <= nblocks; b += stride) {
    int span = b + stride < nblocks ? (az[b + stride] - az[b] + 36000) % 36000 : group_cdeg;
    if (span > kMaxBlockStepCdeg) span = group_cdeg;
    if (pairs && az[b + 1] != az[b]) warn("dual_pair_azimuth_differs");
    const uint8_t* block = pkt.data + kHeaderBytes + kBlockBytes * b + 4;
    for (int f = 0; f < firings; ++f) {
      Firing& fi = firing_[f];
      fi.channels = static_cast<uint16_t>(n);
      fi.returns = is_dual ? 2 : 1;
      fi.stamp_ns = stamp_ns + (b / stride) * group_ns + f * n * kSlotNs;
      for (int c = 0; c < n; ++c) {
        // slot time / group time, exact in integers: 173 slot / 5556 (16P dual: / 2778)
        const int slot = n * f + c;
        const int off = static_cast<int>(span * 173LL * slot / (group_ns / 10));
        fi.slot_azimuth_cdeg[c] = static_cast<uint16_t>((az[b] + off) % 36000);
        fi.dt_ns[c] = static_cast<int32_t>(c * kSlotNs);
        for (int r = 0; r < fi.returns; ++r) {
          const uint8_t* s =
              block + (pairs ? kBlockBytes * r + 3 * c : 3 * (halves ? 16 * r + c : slot));
          fi.raw[r][c] = gate(be16(s));
          fi.intensity[r][c] = s[2];
        }
      }
      fi.azimuth_cdeg = fi.slot_azimuth_cdeg[0];
      sink.on_firing(fi);
    }
  }
}

namespace {
bool detect_helios(const uint8_t* d, size_t n) { return n == kPacketBytes && is_msop(d, n); }
}  // namespace

SensorEntry helios_sensor_entry() {
  return {"helios",
          "RoboSense RS-Helios, 16P or 5515 as its calibration says, MSOP 6699 + DIFOP 7788",
          6699,
          7788,
          detect_helios,
          [](const DecoderOptions& o) -> std::unique_ptr<Decoder> {
            return std::make_unique<HeliosDecoder>(o, HeliosModel::kAuto);
          }};
}

SensorEntry helios16p_sensor_entry() {
  return {"helios16p",
          "RoboSense RS-Helios-16P (16 lasers, 2 firings a block; nebula's reading)",
          6699,
          7788,
          detect_helios,
          [](const DecoderOptions& o) -> std::unique_ptr<Decoder> {
            return std::make_unique<HeliosDecoder>(o, HeliosModel::k16P);
          }};
}

SensorEntry helios5515_sensor_entry() {
  return {"helios5515",
          "RoboSense RS-Helios-5515 (32 lasers, 1 firing a block)",
          6699,
          7788,
          detect_helios,
          [](const DecoderOptions& o) -> std::unique_ptr<Decoder> {
            return std::make_unique<HeliosDecoder>(o, HeliosModel::k5515);
          }};
}

}  // namespace lidarnn
