// Firings -> organized frames (the frame contract of frame.hpp). Frames split per firing at the
// split azimuth; a column is a fixed direction, so missing or reordered packets never shift data.
#pragma once

#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/convert/tables.hpp"
#include "lidarnn/frame/frame.hpp"
#include "lidarnn/sensors/decoder.hpp"

namespace lidarnn {

/// Bytes of closed frames the assembler queues for its reader. The reader takes them after every
/// packet, so it holds the frames of one packet (at most a dozen); the bound is for a sink that
/// does not: past it a closed frame is dropped and counted (`frames_dropped_queue_full`); a frame
/// always fits an empty queue.
inline constexpr size_t kMaxReadyFrameBytes = size_t{256} << 20;

struct AssemblerConfig {
  std::string sensor;
  int channels = 16;
  int column_step_cdeg = 20;
  int split_cdeg = 0;
  std::string stamp_source = "sensor";
  std::shared_ptr<const Calibration> calibration;
  size_t max_ready_bytes = kMaxReadyFrameBytes;
};

/// What the reader takes frames from: the FrameAssembler (firings placed by azimuth) or a
/// decoder's own builder (Decoder::make_frame_builder; Ouster places columns by measurement id).
class FrameBuilder : public FiringSink {
 public:
  /// End of stream: the frame in progress is closed as it is.
  virtual void finish() = 0;
  virtual bool has_frame() const = 0;
  virtual Frame pop() = 0;
  virtual const Counters& counters() const = 0;
};

class FrameAssembler final : public FrameBuilder {
 public:
  explicit FrameAssembler(AssemblerConfig cfg);
  void on_firing(const Firing& f) override;
  /// End of stream: the frame in progress is complete as it is.
  void finish() override;
  bool has_frame() const override { return !ready_.empty(); }
  Frame pop() override;
  size_t ready_bytes() const { return ready_bytes_; }
  const Counters& counters() const override { return counters_; }
  int columns() const { return columns_; }

 private:
  void start(const Firing& f, bool at_split);
  void close(bool by_split);
  void place(const Firing& f, int rel_cdeg);
  void convert_grid(ReturnGrid& g);

  AssemblerConfig cfg_;
  int columns_;
  ConversionTables tables_;
  std::vector<uint8_t> ring_of_channel_;
  std::unique_ptr<Frame> cur_;
  std::vector<int32_t> col_rel_;  // per column: relative azimuth of the firing stored, -1 empty
  std::vector<int64_t> col_stamp_;
  int prev_rel_ = 0;
  bool started_at_split_ = false;
  int64_t next_index_ = 0;
  std::deque<Frame> ready_;
  size_t ready_bytes_ = 0;
  Counters counters_;
  // conversion scratch, kept between frames
  std::vector<uint16_t> conv_raw_, conv_az_;
  std::vector<uint8_t> conv_chan_;
  std::vector<uint32_t> conv_cell_;
  std::vector<float> conv_xyz_;
};

}  // namespace lidarnn
