// Velodyne VLP-16, HDL-32E and VLP-32C: one decoder parameterised by the model (spec §10).
// The packets carry no rpm and no calibration: angles come from the vendor YAML or the
// documented defaults (a counted warning), the rpm from the azimuth advance of the first packets.
#pragma once

#include <array>
#include <vector>

#include "lidarnn/sensors/decoder.hpp"

namespace lidarnn {

/// What distinguishes one Velodyne model from another.
struct VelodyneModel {
  const char* name;
  int channels;
  int firings_per_block;  ///< 2: VLP-16 (16 lasers, slots 0-15 and 16-31); 1: 32-laser models
  int64_t firing_ns;      ///< one firing sequence, recharge included
  int64_t laser_ns;       ///< between consecutive laser shots
  int lasers_per_shot;    ///< lasers fired together (VLP-32C fires pairs)
  double resolution_m;    ///< distance unit
  double min_range_m, max_range_m;
  const double* vertical_deg;    ///< default angles, laser order
  const double* horizontal_deg;  ///< default azimuth offsets (added, clockwise), laser order
};

extern const VelodyneModel kVlp16Model, kHdl32eModel, kVlp32cModel;

class VelodyneDecoder final : public Decoder {
 public:
  VelodyneDecoder(const VelodyneModel& model, const DecoderOptions& opt);
  std::string model() const override { return model_.name; }
  int channels() const override { return model_.channels; }
  int column_step_cdeg() const override;
  double rpm() const override;
  int firings_per_packet() const override;
  std::string return_mode() const override;
  // angles are known from the start (YAML or defaults); packets wait only for the rpm estimate
  bool calibrated() const override { return rpm_known_; }
  void use_default_calibration() override { rpm_known_ = true; }
  std::shared_ptr<const Calibration> calibration() const override { return cal_; }
  PacketKind feed(const Packet& pkt, FiringSink& sink) override;
  std::pair<int, int> default_ports() const override { return {2368, 8308}; }

 private:
  void observe(const uint8_t* d);  // azimuth advance and return mode before the first frame
  void decode(const uint8_t* d, int nblocks, int64_t stamp_ns, FiringSink& sink);

  const VelodyneModel& model_;
  std::shared_ptr<Calibration> cal_;
  uint16_t raw_min_ = 0, raw_max_ = 0;
  bool rpm_known_ = false;
  int mode_byte_ = -1;                // of the first data packet
  std::vector<int> block_step_cdeg_;  // azimuth advance per (distinct) block, observed
  int observed_packets_ = 0;
  double rpm_ = 0;
  bool capture_time_;
  Firing firing_[2];
};

SensorEntry vlp16_sensor_entry();
SensorEntry hdl32e_sensor_entry();
SensorEntry vlp32c_sensor_entry();

}  // namespace lidarnn
