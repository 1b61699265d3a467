#include "lidarnn/frame/assembler.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <limits>

#include "lidarnn/convert/convert.hpp"

namespace lidarnn {

namespace {
constexpr int kFull = 36000;
constexpr int kHalf = 18000;
}  // namespace

void ReturnGrid::resize(size_t cells) {
  xyz_m.assign(3 * cells, std::numeric_limits<float>::quiet_NaN());
  valid.assign(cells, 0);
  intensity.assign(cells, 0);
  raw_distance.assign(cells, 0);
  azimuth_cdeg.assign(cells, kNoAzimuth);
  stamp_ns.assign(cells, 0);
}

size_t ReturnGrid::bytes() const {
  return xyz_m.size() * sizeof(float) + valid.size() + intensity.size() +
         (raw_distance.size() + azimuth_cdeg.size()) * sizeof(uint16_t) +
         stamp_ns.size() * sizeof(int64_t) + range_mm.size() * sizeof(uint32_t) +
         (signal.size() + near_ir.size()) * sizeof(uint16_t);
}

int64_t Frame::valid_points() const {
  int64_t n = 0;
  for (uint8_t v : first.valid) n += v;
  return n;
}

bool FrameView::any_valid() const {
  return std::any_of(valid, valid + cells(), [](uint8_t v) { return v != 0; });
}

FrameAssembler::FrameAssembler(AssemblerConfig cfg)
    : cfg_(std::move(cfg)),
      // a partial last column when the step does not divide 360 deg keeps every firing
      columns_((kFull + cfg_.column_step_cdeg - 1) / cfg_.column_step_cdeg),
      tables_(ConversionTables::build(*cfg_.calibration)),
      ring_of_channel_(cfg_.calibration->ring_of_channel()) {}

void FrameAssembler::start(const Firing& f, bool at_split) {
  started_at_split_ = at_split;
  cur_ = std::make_unique<Frame>();
  Frame& fr = *cur_;
  fr.sensor = cfg_.sensor;
  fr.index = next_index_++;
  fr.rings = cfg_.channels;
  fr.columns = columns_;
  fr.split_cdeg = cfg_.split_cdeg;
  fr.column_step_cdeg = cfg_.column_step_cdeg;
  fr.stamp_source = cfg_.stamp_source;
  fr.calibration = cfg_.calibration;
  fr.channel_of_ring.resize(cfg_.channels);
  for (int c = 0; c < cfg_.channels; ++c)
    fr.channel_of_ring[ring_of_channel_[c]] = static_cast<uint8_t>(c);
  fr.first.resize(fr.cells());
  fr.stamp_ns = f.stamp_ns;
  col_rel_.assign(columns_, -1);
  col_stamp_.assign(columns_, 0);
}

void FrameAssembler::close(bool by_split) {
  if (!cur_) return;
  const bool filled = static_cast<double>(cur_->firings) >= kMinCompleteFill * columns_;
  cur_->complete = started_at_split_ && by_split && filled;
  if (cur_->firings > 0 && !ready_.empty() && ready_bytes_ + cur_->bytes() > cfg_.max_ready_bytes) {
    counters_["frames_dropped_queue_full"] += 1;
  } else if (cur_->firings > 0) {
    const auto t0 = std::chrono::steady_clock::now();
    convert_grid(cur_->first);
    if (cur_->second) convert_grid(*cur_->second);
    cur_->convert_ns =
        std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - t0)
            .count();
    counters_["complete_frames"] += cur_->complete;
    counters_["frames"] += 1;
    counters_["gap_firings"] += cur_->gap_firings;
    ready_bytes_ += cur_->bytes();
    ready_.push_back(std::move(*cur_));
  }
  cur_.reset();
}

// At the end of the stream a frame is whole if it reached the split's last column anyway.
void FrameAssembler::finish() { close(prev_rel_ >= kFull - 2 * cfg_.column_step_cdeg); }

Frame FrameAssembler::pop() {
  Frame f = std::move(ready_.front());
  ready_.pop_front();
  ready_bytes_ -= f.bytes();
  return f;
}

void FrameAssembler::on_firing(const Firing& f) {
  const int rel = ((f.azimuth_cdeg - cfg_.split_cdeg) % kFull + kFull) % kFull;
  if (!cur_) {
    start(f, rel < cfg_.column_step_cdeg);  // a stream that begins at the split begins whole
  } else if (rel + kHalf < prev_rel_) {
    close(true);  // the azimuth passed the split: a new revolution
    start(f, true);
  } else if (rel > prev_rel_ + kHalf) {
    // just behind the split while the new frame has begun: a late packet of the closed frame
    counters_["late_firings_dropped"] += 1;
    return;
  }
  if (cur_->firings > 0 && rel < prev_rel_) {
    counters_["reordered_firings"] += 1;  // placed by azimuth all the same
  } else {
    if (cur_->firings > 0) {
      const int missing = (rel - prev_rel_) / cfg_.column_step_cdeg - 1;
      if (missing > 0) cur_->gap_firings += missing;
    }
    prev_rel_ = rel;
  }
  place(f, rel);
}

void FrameAssembler::place(const Firing& f, int rel) {
  Frame& fr = *cur_;
  const int col = rel / cfg_.column_step_cdeg;
  if (col_rel_[col] >= 0) {
    if (col_rel_[col] == rel && col_stamp_[col] == f.stamp_ns) {
      ++fr.duplicates;
      counters_["duplicate_firings"] += 1;
      return;
    }
    // Two firings in one column (a revolution holds a non-integral number of firings): keep the
    // one nearer the column centre, so each column stays one fixed direction.
    ++fr.collisions;
    counters_["column_collisions"] += 1;
    const int centre2 = (2 * col + 1) * cfg_.column_step_cdeg;  // twice the centre
    if (std::abs(2 * rel - centre2) >= std::abs(2 * col_rel_[col] - centre2)) return;
    --fr.firings;
  }
  col_rel_[col] = rel;
  col_stamp_[col] = f.stamp_ns;
  ++fr.firings;
  fr.end_stamp_ns = std::max(fr.end_stamp_ns, f.stamp_ns);
  fr.stamp_ns = std::min(fr.stamp_ns, f.stamp_ns);

  const int nch = f.channels;
  for (int r = 0; r < f.returns; ++r) {
    if (r == 1 && !fr.second) {
      fr.second.emplace();
      fr.second->resize(fr.cells());
    }
    ReturnGrid& g = r == 0 ? fr.first : *fr.second;
    for (int c = 0; c < nch; ++c) {
      const size_t cell = static_cast<size_t>(ring_of_channel_[c]) * columns_ + col;
      g.valid[cell] = f.raw[r][c] != 0;
      g.raw_distance[cell] = f.raw[r][c];
      g.intensity[cell] = f.intensity[r][c];
      g.azimuth_cdeg[cell] = f.slot_azimuth_cdeg[c];
      g.stamp_ns[cell] = f.stamp_ns + f.dt_ns[c];
    }
  }
}

// The conversion stage (paper §II-A) runs once per frame over every cell a firing reached, in
// one tight loop, and is timed on its own (Frame::convert_ns).
void FrameAssembler::convert_grid(ReturnGrid& g) {
  const size_t cells = g.valid.size();
  conv_raw_.clear();
  conv_chan_.clear();
  conv_az_.clear();
  conv_cell_.clear();
  for (size_t cell = 0; cell < cells; ++cell) {
    if (g.azimuth_cdeg[cell] == kNoAzimuth) continue;
    conv_raw_.push_back(g.raw_distance[cell]);
    conv_chan_.push_back(cur_->channel_of_ring[cell / columns_]);
    conv_az_.push_back(g.azimuth_cdeg[cell]);
    conv_cell_.push_back(static_cast<uint32_t>(cell));
  }
  conv_xyz_.resize(3 * conv_cell_.size());
  convert_float(tables_, conv_raw_.data(), conv_chan_.data(), conv_az_.data(), conv_cell_.size(),
                conv_xyz_.data());
  for (size_t i = 0; i < conv_cell_.size(); ++i)
    for (int k = 0; k < 3; ++k) g.xyz_m[3 * size_t(conv_cell_[i]) + k] = conv_xyz_[3 * i + k];
}

}  // namespace lidarnn
