#include "lidarnn/sensors/robosense/rs_common.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace lidarnn::robosense {

bool is_difop(const uint8_t* data, size_t size) {
  return size == kPacketBytes && std::memcmp(data, kDifopMagic, sizeof kDifopMagic) == 0;
}

int64_t days_from_civil(int64_t y, unsigned m, unsigned d) {
  // Howard Hinnant's algorithm: exact for every Gregorian date.
  y -= m <= 2;
  const int64_t era = (y >= 0 ? y : y - 399) / 400;
  const unsigned yoe = static_cast<unsigned>(y - era * 400);
  const unsigned doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const unsigned doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + static_cast<int64_t>(doe) - 719468;
}

std::optional<int64_t> ymd_time_ns(const uint8_t* p) {
  const unsigned year = 2000u + p[0], month = p[1], day = p[2], hour = p[3], minute = p[4],
                 second = p[5];
  const unsigned ms = be16(p + 6), us = be16(p + 8);
  if (month < 1 || month > 12 || day < 1 || day > 31 || hour > 23 || minute > 59 || second > 60 ||
      ms > 999 || us > 999)
    return std::nullopt;
  const int64_t days = days_from_civil(year, month, day);
  const int64_t s = ((days * 24 + hour) * 60 + minute) * 60 + second;
  return s * 1000000000LL + int64_t{ms} * 1000000 + int64_t{us} * 1000;
}

std::optional<int64_t> unix_time_ns(const uint8_t* p) {
  int64_t s = 0;
  for (int i = 0; i < 6; ++i) s = (s << 8) | p[i];
  const uint32_t us =
      (uint32_t{p[6]} << 24) | (uint32_t{p[7]} << 16) | (uint32_t{p[8]} << 8) | p[9];
  // 48 bits of seconds overflow int64 nanoseconds past 2^63 / 1e9 s (year 2262): such a stamp
  // is a corrupt header, not a time (found by the malformed corpus under UBSan)
  if (us >= 1000000 || s > 9'000'000'000LL) return std::nullopt;
  return s * 1000000000LL + int64_t{us} * 1000;
}

std::optional<int> signed_angle_units(const uint8_t* p) {
  if (p[0] > 1) return std::nullopt;
  const int v = be16(p + 1);
  return p[0] == 1 ? -v : v;
}

double temperature_c(const uint8_t* p38) {
  const int v = ((p38[1] & 0x7F) << 5) | (p38[0] >> 3);
  return (p38[1] & 0x80 ? -v : v) * 0.0625;
}

int nominal_firing_step_cdeg(double rpm, double firing_us) {
  int rps = static_cast<int>(rpm) / 60;
  if (rps == 0) rps = 10;
  return static_cast<int>(std::lround(36000.0 * rps * firing_us * 1e-6));
}

namespace {
template <typename T>
T median(std::vector<T> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}
}  // namespace

void RateEstimator::observe(const uint8_t* msop, int64_t stamp_ns) {
  if (packet_dt_ns_.size() >= 64) return;  // enough for a median
  if (last_stamp_ns_ != 0) {
    const int64_t dt = stamp_ns - last_stamp_ns_;
    if (dt > 0 && dt < 10000000) packet_dt_ns_.push_back(dt);
  }
  last_stamp_ns_ = stamp_ns;
  for (int b = 0; b + 1 < kBlocks; ++b) {
    const uint8_t* p = msop + kHeaderBytes + kBlockBytes * b;
    if (p[0] != 0xFF || p[1] != 0xEE || p[100] != 0xFF || p[101] != 0xEE) break;
    const int a0 = be16(p + 2), a1 = be16(p + 102);
    if (a0 >= 36000 || a1 >= 36000) break;
    const int step = (a1 - a0 + 36000) % 36000;
    if (step > 0 && step <= kMaxBlockStepCdeg) block_step_cdeg_.push_back(step);
  }
}

int64_t RateEstimator::median_period_ns() const { return median(packet_dt_ns_); }
int RateEstimator::median_block_step_cdeg() const { return median(block_step_cdeg_); }

double RateEstimator::rpm(double block_us) const {
  if (block_step_cdeg_.empty()) return 600;
  const double rpm = median(block_step_cdeg_) / 36000.0 / (block_us * 1e-6) * 60.0;
  const double choices[] = {300, 600, 1200};  // the motor's settable speeds
  return *std::min_element(std::begin(choices), std::end(choices), [&](double a, double b) {
    return std::abs(a - rpm) < std::abs(b - rpm);
  });
}

}  // namespace lidarnn::robosense
