#include "lidarnn/sensors/velodyne/velodyne.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <string>

#include "lidarnn/error.hpp"
#include "lidarnn/sensors/velodyne/velodyne_common.hpp"

namespace lidarnn {

using namespace velodyne;

namespace {

// VLP-16 laser order, spec §10.2 (VLP-16 manual); no azimuth offsets.
constexpr double kVlp16Vertical[16] = {-15, 1, -13, 3,  -11, 5,  -9, 7,
                                       -7,  9, -5,  11, -3,  13, -1, 15};
constexpr double kZero32[32] = {};
// HDL-32E: -30.67 .. +10.67 deg interleaved, no rot corrections (HDL-32E manual laser table;
// ros-drivers/velodyne velodyne_pointcloud/params/32db.yaml, same values in radians).
constexpr double kHdl32eVertical[32] = {-30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33,
                                        -25.33, -4.00, -24.00, -2.67, -22.67, -1.33, -21.33, 0.00,
                                        -20.00, 1.33,  -18.67, 2.67,  -17.33, 4.00,  -16.00, 5.33,
                                        -14.67, 6.67,  -13.33, 8.00,  -12.00, 9.33,  -10.67, 10.67};
// VLP-32C: vertical angle and azimuth offset per laser from the VLP-32C user manual's laser
// table; the nebula VLP32_calibration.yaml in shared/data holds the same numbers (radians, with
// rot_correction = -offset).
constexpr double kVlp32cVertical[32] = {
    -25,    -1,     -1.667, -15.639, -11.31, 0,      -0.667, -8.843, -7.254, 0.333,  -0.333,
    -6.148, -5.333, 1.333,  0.667,   -4,     -4.667, 1.667,  1,      -3.667, -3.333, 3.333,
    2.333,  -2.667, -3,     7,       4.667,  -2.333, -2,     15,     10.333, -1.333};
constexpr double kVlp32cHorizontal[32] = {
    1.4, -4.2, 1.4, -1.4, 1.4, -1.4, 4.2, -1.4, 1.4, -4.2, 1.4, -1.4, 4.2, -1.4, 4.2, -1.4,
    1.4, -4.2, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4, 1.4, -1.4, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4};

constexpr int kMinRpm = 300, kMaxRpm = 1200, kRpmStep = 60;  // the motor's settable speeds
constexpr size_t kObserveSteps = 24;  // block steps measured before the first frame
// Packets watched for those steps (a real one gives 11, 5 in dual mode); past this the rpm comes
// from the steps seen, or is the factory 600 (counted: rpm_not_measured). 32 packets are under
// one revolution at any settable speed (1200 rpm: 37 packets), so no frame waits longer than its
// own packets, whatever the azimuths hold.
constexpr int kObserveMaxPackets = 32;

bool starts_like_data(const uint8_t* d, size_t n) { return n >= 2 && block_flag_ok(d); }

int64_t block_ns(const VelodyneModel& m) { return m.firings_per_block * m.firing_ns; }

// Factory calibrations of one model stay within a fraction of a degree of its nominal laser
// table; models differ by degrees (laser 0: VLP-32C -25, HDL-32E -30.67).
constexpr double kModelToleranceDeg = 2.0;

void check_model(const Calibration& cal, const VelodyneModel& m, const std::string& path) {
  for (int c = 0; c < m.channels; ++c) {
    if (std::abs(cal.vertical_deg[c] - m.vertical_deg[c]) <= kModelToleranceDeg) continue;
    char msg[160];
    std::snprintf(msg, sizeof msg,
                  ": laser %d at %.2f deg, the %s's laser %d at %.2f deg (a "
                  "calibration for another model?)",
                  c, cal.vertical_deg[c], m.name, c, m.vertical_deg[c]);
    throw Error(path + msg);
  }
}

// Largest plausible advance per block (1200 rpm, with margin); larger jumps are blind zones.
int max_block_step_cdeg(const VelodyneModel& m) {
  return static_cast<int>(1.5 * 36000.0 * kMaxRpm / 60.0 * block_ns(m) * 1e-9);
}

}  // namespace

// Timing: VLP-16 spec §10.2 (2.304 us per laser, 55.296 us per firing, two per block).
// HDL-32E manual: 1.152 us per laser, 46.08 us per firing (= block). VLP-32C manual (firing
// timing section; ROS velodyne rawdata.cc uses the same): 16 shots of a laser pair, 2.304 us
// apart, 55.296 us per firing (= block). Ranges: datasheets (VLP-16 100 m, HDL-32E 80-100 m,
// VLP-32C 200 m) with the ROS driver's 130 m upper gate for the 2 mm models; 0.4 m below.
const VelodyneModel kVlp16Model = {"vlp16", 16,  2,     55296,          2304,   1,
                                   0.002,   0.4, 130.0, kVlp16Vertical, kZero32};
const VelodyneModel kHdl32eModel = {"hdl32e", 32,  1,     46080,           1152,   1,
                                    0.002,    0.4, 130.0, kHdl32eVertical, kZero32};
// 4 mm units: the nebula YAML's distance_resolution, and the reference cloud agrees.
const VelodyneModel kVlp32cModel = {
    "vlp32c", 32, 1, 55296, 2304, 2, 0.004, 0.4, 200.0, kVlp32cVertical, kVlp32cHorizontal};

VelodyneDecoder::VelodyneDecoder(const VelodyneModel& model, const DecoderOptions& opt)
    : model_(model),
      cal_(std::make_shared<Calibration>()),
      capture_time_(opt.time_source == "capture") {
  const int n = model.channels;
  if (!opt.calibration_file.empty()) {
    YamlCalibration y = read_velodyne_yaml(opt.calibration_file, n, model.name);
    check_model(y.cal, model, opt.calibration_file);
    *cal_ = std::move(y.cal);
    if (y.offsets_ignored > 0) warn("calibration_offsets_ignored", y.offsets_ignored);
  } else {
    cal_->vertical_deg.assign(model.vertical_deg, model.vertical_deg + n);
    cal_->horizontal_deg.assign(model.horizontal_deg, model.horizontal_deg + n);
    cal_->distance_resolution_m = 0;
    cal_->source = "default";
    warn("no_calibration_default_angles");
  }
  if (opt.distance_resolution_m > 0)
    cal_->distance_resolution_m = opt.distance_resolution_m;
  else if (cal_->distance_resolution_m <= 0)
    cal_->distance_resolution_m = model.resolution_m;
  cal_->rx_m = opt.rx_m.value_or(0.0);  // offsets of the stock calibrations are 0
  cal_->rz_m = 0.0;
  const double lo = opt.min_range_m > 0 ? opt.min_range_m : model.min_range_m;
  const double hi = opt.max_range_m > 0 ? opt.max_range_m : model.max_range_m;
  const double res = cal_->distance_resolution_m;
  raw_min_ = static_cast<uint16_t>(std::clamp(std::ceil(lo / res - 1e-9), 1.0, 65535.0));
  raw_max_ = static_cast<uint16_t>(std::clamp(std::floor(hi / res + 1e-9), 1.0, 65535.0));
}

double VelodyneDecoder::rpm() const {
  if (rpm_ > 0) return rpm_;
  if (block_step_cdeg_.empty()) return 600;  // factory default speed
  const double mean = std::accumulate(block_step_cdeg_.begin(), block_step_cdeg_.end(), 0.0) /
                      static_cast<double>(block_step_cdeg_.size());
  const double rpm = mean / 36000.0 / (block_ns(model_) * 1e-9) * 60.0;
  const double snapped = kMinRpm + kRpmStep * std::round((rpm - kMinRpm) / kRpmStep);
  return std::clamp(snapped, double{kMinRpm}, double{kMaxRpm});
}

int VelodyneDecoder::column_step_cdeg() const {
  return std::max(1,
                  static_cast<int>(std::lround(36000.0 * rpm() / 60.0 * model_.firing_ns * 1e-9)));
}

int VelodyneDecoder::firings_per_packet() const {
  return (mode_byte_ == kModeDual ? kBlocks / 2 : kBlocks) * model_.firings_per_block;
}

std::string VelodyneDecoder::return_mode() const {
  switch (mode_byte_) {
    case kModeStrongest:
      return "strongest";
    case kModeLast:
      return "last";
    case kModeDual:
      return "dual";
    default:
      return "unknown";
  }
}

void VelodyneDecoder::observe(const uint8_t* d) {
  if (mode_byte_ < 0) mode_byte_ = d[kModeOffset];
  const int stride = d[kModeOffset] == kModeDual ? 2 : 1;  // dual: pairs share the azimuth
  const int max_step = max_block_step_cdeg(model_);
  for (int b = 0; b + stride < kBlocks; b += stride) {
    const uint8_t* p = d + kBlockBytes * b;
    const uint8_t* q = d + kBlockBytes * (b + stride);
    if (!block_flag_ok(p) || !block_flag_ok(q)) break;
    const int a0 = le16(p + 2), a1 = le16(q + 2);
    if (a0 > 36000 || a1 > 36000) break;
    const int step = (a1 - a0 + 36000) % 36000;
    if (step > 0 && step <= max_step) block_step_cdeg_.push_back(step);
  }
  ++observed_packets_;
  if (block_step_cdeg_.size() >= kObserveSteps || observed_packets_ >= kObserveMaxPackets) {
    if (block_step_cdeg_.size() < kObserveSteps) warn("rpm_not_measured");
    rpm_ = rpm();
    rpm_known_ = true;
  }
}

PacketKind VelodyneDecoder::feed(const Packet& pkt, FiringSink& sink) {
  const uint8_t* d = pkt.data;
  if (pkt.size == kPositionBytes) return PacketKind::kInfo;  // GPS/PPS: nothing to decode
  if (!starts_like_data(d, pkt.size)) return PacketKind::kForeign;
  if (pkt.size != kPacketBytes) {
    warn("velodyne_bad_length");
    return PacketKind::kMalformed;
  }
  int nblocks = 0;
  for (; nblocks < kBlocks; ++nblocks) {
    const uint8_t* p = d + kBlockBytes * nblocks;
    if (!block_flag_ok(p)) {
      warn("bad_block_flag");  // the blocks before it are good
      break;
    }
    if (le16(p + 2) > 36000) {  // 36000 itself occurs at the wrap (real captures): read as 0
      warn("bad_block_azimuth");
      break;
    }
  }
  if (!rpm_known_) {
    observe(d);
    return PacketKind::kData;
  }
  int64_t stamp_ns = pkt.capture_ns;
  if (!capture_time_) {
    if (auto t = hour_stamp_ns(le32(d + kStampOffset), pkt.capture_ns))
      stamp_ns = *t;
    else
      warn("sensor_time_invalid_used_capture_time");
  }
  decode(d, nblocks, stamp_ns, sink);
  return PacketKind::kData;
}

void VelodyneDecoder::decode(const uint8_t* d, int nblocks, int64_t stamp_ns, FiringSink& sink) {
  const bool dual = d[kModeOffset] == kModeDual;
  const int stride = dual ? 2 : 1;
  const int fb = model_.firings_per_block;
  const int64_t bns = block_ns(model_);
  const int nominal = column_step_cdeg() * fb;
  const int distinct = nblocks / stride;  // a dual block without its partner is dropped
  auto az = [d, stride](int i) { return le16(d + kBlockBytes * stride * i + 2) % 36000; };
  auto gate = [this](uint16_t raw) -> uint16_t {
    return raw < raw_min_ || raw > raw_max_ ? 0 : raw;
  };
  int delta = nominal;
  for (int i = 0; i < distinct; ++i) {
    const int a = az(i);
    if (dual && le16(d + kBlockBytes * (2 * i + 1) + 2) % 36000 != a)
      warn("dual_pair_azimuth_mismatch");
    // azimuth difference to the next distinct block; the last block reuses the previous one
    if (i + 1 < distinct) {
      delta = (az(i + 1) - a + 36000) % 36000;
      if (delta == 0 || delta > 2 * nominal) delta = nominal;  // blind zone or a gap
    }
    for (int f = 0; f < fb; ++f) {
      Firing& fi = firing_[f];
      fi.channels = static_cast<uint16_t>(model_.channels);
      fi.returns = dual ? 2 : 1;
      fi.stamp_ns = stamp_ns + (static_cast<int64_t>(i) * fb + f) * model_.firing_ns;
      for (int c = 0; c < model_.channels; ++c) {
        const int64_t dt = model_.laser_ns * (c / model_.lasers_per_shot);
        const int64_t t = f * model_.firing_ns + dt;
        const int off = static_cast<int>((2 * delta * t + bns) / (2 * bns));  // rounded
        fi.slot_azimuth_cdeg[c] = static_cast<uint16_t>((a + off) % 36000);
        fi.dt_ns[c] = static_cast<int32_t>(dt);
        for (int r = 0; r < fi.returns; ++r) {
          const uint8_t* s = d + kBlockBytes * (stride * i + r) + 4 + 3 * (model_.channels * f + c);
          fi.raw[r][c] = gate(le16(s));
          fi.intensity[r][c] = s[2];
        }
      }
      fi.azimuth_cdeg = fi.slot_azimuth_cdeg[0];
      sink.on_firing(fi);
    }
  }
}

namespace {

bool product_is(const uint8_t* d, uint8_t id) { return d[kProductOffset] == id; }

template <const VelodyneModel& M>
std::unique_ptr<Decoder> make(const DecoderOptions& o) {
  return std::make_unique<VelodyneDecoder>(M, o);
}

}  // namespace

// Old VLP-16 firmware (VeloView and lidar-utils captures) reports 0x21 like the HDL-32E: the
// slot layout tells them apart (firing_layout).
SensorEntry vlp16_sensor_entry() {
  return {"vlp16",
          "Velodyne VLP-16 (Puck), data 2368 + position 8308",
          kDataPort,
          kPositionPort,
          [](const uint8_t* d, size_t n) {
            return is_data_packet(d, n) &&
                   (product_is(d, kProductVlp16) ||
                    (product_is(d, kProductHdl32e) && firing_layout(d) == 1));
          },
          make<kVlp16Model>};
}

SensorEntry hdl32e_sensor_entry() {
  return {"hdl32e",
          "Velodyne HDL-32E, data 2368 + position 8308",
          kDataPort,
          kPositionPort,
          [](const uint8_t* d, size_t n) {
            return is_data_packet(d, n) && product_is(d, kProductHdl32e) && firing_layout(d) == -1;
          },
          make<kHdl32eModel>};
}

SensorEntry vlp32c_sensor_entry() {
  return {"vlp32c",
          "Velodyne VLP-32C (Ultra Puck), data 2368 + position 8308",
          kDataPort,
          kPositionPort,
          [](const uint8_t* d, size_t n) {
            return is_data_packet(d, n) && product_is(d, kProductVlp32c);
          },
          make<kVlp32cModel>};
}

}  // namespace lidarnn
