// RoboSense RS-Helios family (spec §8): one decoder, two readings of the same MSOP layout, the
// 16-laser RS-Helios-16P and the 32-laser RS-Helios-5515 (decisions and evidence in the .cpp and
// docs/sensors.md). The model is chosen with the calibration, as the packets share their magic.
#pragma once

#include <array>
#include <optional>
#include <vector>

#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/sensors/robosense/rs_common.hpp"

namespace lidarnn {

/// Helios family MSOP ID (4 bytes); the RS-16's 8-byte ID differs at byte 3 (0x0A).
inline constexpr uint8_t kHeliosMsopMagic[4] = {0x55, 0xAA, 0x05, 0x5A};

/// Nominal vertical angles (RS-Helios-16P datasheet: -15..+15 deg in 2 deg steps), channel
/// order ascending: used without DIFOP or file, with a warning.
extern const std::array<double, 16> kHelios16pDefaultVerticalDeg;

enum class HeliosModel { kAuto, k16P, k5515 };

/// What a Helios DIFOP says, parsed without judging it.
struct HeliosDifop {
  int rpm = 0;
  int return_mode_byte = -1;  ///< offset 300: 0x00 dual, 0x04 strongest, 0x05 last, 0x06 first
  /// The 32 (sign, BE u16 0.01 deg) records at 468 / 564; absent if records 0-15 are all
  /// 0x00 / 0xFF; a blank second half reads as zeros.
  std::optional<std::vector<double>> vertical_deg, horizontal_deg;
  bool bad_sign_byte[2] = {false, false};  ///< in records 0-15 / 16-31
};
std::optional<HeliosDifop> parse_helios_difop(const uint8_t* data, size_t size);

/// The auto-detection rule: 32 valid, distinct vertical angles spanning more than 35 deg mean
/// the 32-laser Helios-5515 (a 16P's 16 angles span 30 deg; a blank or copied second half
/// repeats values).
bool helios_difop_is_32_beam(const HeliosDifop& d);

class HeliosDecoder final : public Decoder {
 public:
  /// model kAuto: decided by the calibration (DIFOP rule above, or the file's row count: 16 or
  /// 32); 16P when neither comes (default angles).
  HeliosDecoder(const DecoderOptions& opt, HeliosModel model);
  /// "helios" while the model is undecided (the reader asks only once calibrated).
  std::string model() const override;
  /// Undecided: the 16P values, the fallback without calibration.
  int channels() const override { return is5515() ? 32 : 16; }
  int column_step_cdeg() const override;
  double rpm() const override;
  int firings_per_packet() const override { return (is5515() ? 12 : 24) / (dual() ? 2 : 1); }
  std::string return_mode() const override;
  bool calibrated() const override { return calibrated_; }
  void use_default_calibration() override;
  std::shared_ptr<const Calibration> calibration() const override { return cal_; }
  PacketKind feed(const Packet& pkt, FiringSink& sink) override;
  std::pair<int, int> default_ports() const override { return {6699, 7788}; }

 private:
  bool is5515() const { return model_ == HeliosModel::k5515; }
  void on_difop(const HeliosDifop& d);
  bool dual() const;
  void decode_msop(const Packet& pkt, int64_t stamp_ns, FiringSink& sink);

  DecoderOptions opt_;
  HeliosModel model_;
  std::shared_ptr<Calibration> cal_;
  bool calibrated_ = false;
  bool have_difop_ = false;
  bool angles_from_difop_ = false;
  bool fixed_resolution_ = false;  // user override: byte 17 ignored
  double difop_rpm_ = 0;
  int mode_byte_ = -1;
  double min_range_m_, max_range_m_;
  robosense::RateEstimator rate_;
  Firing firing_[2];
};

/// "helios": model from the calibration (what sensor="auto" picks); "helios16p" / "helios5515":
/// forced (helios16p is nebula's reading of the real capture).
SensorEntry helios_sensor_entry();
SensorEntry helios16p_sensor_entry();
SensorEntry helios5515_sensor_entry();

}  // namespace lidarnn
