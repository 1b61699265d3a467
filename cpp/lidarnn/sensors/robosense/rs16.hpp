// RoboSense RS-16 (RS-LiDAR-16): MSOP + DIFOP, single and dual return (spec §2-§6).
#pragma once

#include <array>
#include <vector>

#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/sensors/robosense/rs_common.hpp"

namespace lidarnn {

inline constexpr uint8_t kRs16MsopMagic[8] = {0x55, 0xAA, 0x05, 0x0A, 0x5A, 0xA5, 0x50, 0xA0};

/// Nominal vertical angles (spec §4), channel order: used without DIFOP or file, with a warning.
extern const std::array<double, 16> kRs16DefaultVerticalDeg;

/// What an RS-16 DIFOP says, parsed without judging it (tests and `lidarnn info` use it too).
struct Rs16Difop {
  int rpm = 0;
  int return_mode_byte = -1;                        ///< offset 300: 0 dual, 1 strongest, 2 last
  std::optional<std::vector<double>> vertical_deg;  ///< absent if all 0x00 / all 0xFF
  bool one_cm_firmware = false;  ///< ros_rslidar heuristic on TOP_FRM bytes 41-43
  uint16_t fov_start_cdeg = 0, fov_end_cdeg = 36000;
};
std::optional<Rs16Difop> parse_rs16_difop(const uint8_t* data, size_t size);

class Rs16Decoder final : public Decoder {
 public:
  explicit Rs16Decoder(const DecoderOptions& opt);
  std::string model() const override { return "rs16"; }
  int channels() const override { return 16; }
  int column_step_cdeg() const override;
  double rpm() const override;
  int firings_per_packet() const override { return dual() ? 12 : 24; }
  std::string return_mode() const override;
  bool calibrated() const override { return calibrated_; }
  void use_default_calibration() override;
  std::shared_ptr<const Calibration> calibration() const override { return cal_; }
  PacketKind feed(const Packet& pkt, FiringSink& sink) override;
  std::pair<int, int> default_ports() const override { return {6699, 7788}; }

 private:
  void on_difop(const Rs16Difop& d);
  bool dual() const;
  void decode_msop(const Packet& pkt, int64_t stamp_ns, FiringSink& sink);

  DecoderOptions opt_;
  std::shared_ptr<Calibration> cal_;
  bool calibrated_ = false;
  bool have_difop_ = false;
  bool angles_from_difop_ = false;
  double difop_rpm_ = 0;
  int mode_byte_ = -1;  // from DIFOP
  double min_range_m_, max_range_m_;
  uint16_t raw_min_ = 0, raw_max_ = 0;
  // estimates from data packets, used until/unless a DIFOP says otherwise
  robosense::RateEstimator rate_;
  Firing firing_[2];
};

SensorEntry rs16_sensor_entry();

}  // namespace lidarnn
