// Ouster OS-0 / OS-1 / OS-2 lidar packets, driven by the sensor metadata JSON (metadata.hpp).
// The packets carry whole columns (every beam at one encoder position) with a measurement id, so
// the decoder builds its frames itself: a column goes to its measurement id, each beam's row is
// shifted by its pixel_shift_by_row (destaggered), rows are ordered by elevation (ring 0 the
// lowest) and x y z are those of ouster-sdk's XYZLut in the sensor frame (range x direction +
// offset, the beam origin offset and lidar_to_sensor_transform included).
#pragma once

#include <deque>
#include <memory>
#include <vector>

#include "lidarnn/frame/assembler.hpp"
#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/sensors/ouster/metadata.hpp"

namespace lidarnn {

namespace ouster {

/// Where each (beam, measurement id) goes and what it converts to, computed once per metadata.
struct Geometry {
  int w = 0, h = 0;
  std::vector<uint32_t> row_base;  ///< per beam: first cell of its row (rows by elevation)
  std::vector<int> shift;          ///< per beam: destagger shift, 0..w-1
  std::vector<uint8_t> channel_of_ring;
  std::vector<uint16_t> azimuth_cdeg;  ///< per measurement id: sensor frame, clockwise
  std::vector<double> dir, off;        ///< per destaggered cell, 3 each: m per mm, m

  Geometry(const Metadata& m, const Calibration& cal);
  size_t cell(int beam, int mid) const {
    const int col = mid + shift[beam];  // both in 0..w-1
    return row_base[beam] + static_cast<size_t>(col >= w ? col - w : col);
  }
};

}  // namespace ouster

/// Frames from Ouster lidar packets: the reader's frame builder for this decoder.
class OusterFrames final : public FrameBuilder {
 public:
  OusterFrames(std::shared_ptr<const ouster::Metadata> meta,
               std::shared_ptr<const ouster::Geometry> geo, std::shared_ptr<const Calibration> cal,
               const AssemblerConfig& cfg, const DecoderOptions& opt);
  void on_firing(const Firing&) override {}  // columns come through add_packet()
  /// One lidar packet of the metadata's size (the decoder checked it); `columns` whole columns.
  void add_packet(const Packet& p, int columns);
  void finish() override { close(); }
  bool has_frame() const override { return !ready_.empty(); }
  Frame pop() override;
  const Counters& counters() const override { return counters_; }

  /// A column of the packet in hand that passed its checks: its pixels and measurement id.
  struct Accepted {
    const uint8_t* pixels;
    int mid;
  };

 private:
  void start(uint32_t frame_id);
  void close();
  int accept_column(const uint8_t* col, int64_t stamp_ns);
  void store_columns();
  void convert(ReturnGrid& g);

  std::shared_ptr<const ouster::Metadata> meta_;
  std::shared_ptr<const ouster::Geometry> geo_;
  const ouster::Layout& layout_;
  AssemblerConfig cfg_;
  double min_range_mm_ = 0, max_range_mm_ = 0;
  bool capture_time_ = false;
  int w_, h_;
  std::vector<uint32_t> row_base_;  // per beam: first cell of its row
  std::vector<int> shift_;          // per beam: destagger shift, 0..w-1
  std::vector<uint8_t> channel_of_ring_;
  std::vector<uint16_t> azimuth_cdeg_;     // per measurement id, sensor frame, clockwise
  std::vector<double> lut_dir_, lut_off_;  // per cell (destaggered): 3 each; mm -> m folded in
  std::unique_ptr<Frame> cur_;
  uint32_t frame_id_ = 0, closed_frame_id_ = 0;
  bool any_closed_ = false;
  std::vector<uint8_t> seen_;       // per measurement id of the frame in progress
  std::vector<int64_t> col_stamp_;  // per measurement id: its column's time
  std::vector<Accepted> run_;       // the packet's columns to store
  int last_mid_ = -1;
  int64_t next_index_ = 0;
  std::deque<Frame> ready_;
  Counters counters_;
};

class OusterDecoder final : public Decoder {
 public:
  explicit OusterDecoder(const DecoderOptions& opt);
  std::string model() const override { return "ouster"; }
  int channels() const override { return meta_->beams(); }
  int column_step_cdeg() const override;
  double rpm() const override { return rpm_; }
  int firings_per_packet() const override { return meta_->columns_per_packet; }
  std::string return_mode() const override;
  bool calibrated() const override { return true; }  // the metadata holds the calibration
  void use_default_calibration() override {}
  std::shared_ptr<const Calibration> calibration() const override { return cal_; }
  PacketKind feed(const Packet& pkt, FiringSink& sink) override;
  std::pair<int, int> default_ports() const override {
    return {meta_->udp_port_lidar, meta_->udp_port_imu};
  }
  std::unique_ptr<FrameBuilder> make_frame_builder(const AssemblerConfig& cfg) const override;
  const ouster::Metadata& metadata() const { return *meta_; }

 private:
  int whole_columns(const Packet& pkt);
  bool packet_type_ok(const uint8_t* d) const;

  DecoderOptions opt_;
  std::shared_ptr<const ouster::Metadata> meta_;
  std::shared_ptr<Calibration> cal_;
  std::shared_ptr<const ouster::Geometry> geo_;
  double rpm_ = 600;
};

SensorEntry ouster_sensor_entry();

/// The metadata a capture has beside it, as ouster-sdk looks for it: the capture's name with
/// its extension replaced by .json, if that file exists and holds Ouster metadata; else "".
std::string ouster_metadata_beside(const std::string& capture);

}  // namespace lidarnn
