// An organized frame: a rings x columns grid in laser order starting at the split azimuth
// (paper §II-B: "takes the data at 0 degrees as the starting data for each frame ... stores data
// sequentially"). The contract (docs/frame_contract.md):
//   * row = ring (rank of the channel's vertical angle, 0 = lowest);
//   * column = floor(((alpha_firing - split) mod 360 deg) / column_step), alpha_firing being the
//     encoder azimuth of the firing's first laser; a column is a fixed direction in every frame;
//   * cells no firing reached (dropped packets, blind zones) stay in place, invalid, stamp 0;
//   * a cell whose firing had no return (raw 0 or outside the range gate) is invalid but keeps
//     its stamp and azimuth.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "lidarnn/sensors/calibration.hpp"

namespace lidarnn {

inline constexpr uint16_t kNoAzimuth = 0xFFFF;

/// Share of the columns a complete frame's firings fill at least. A revolution fills them all but
/// a firing or two (collisions); the VLP-32C capture's 181 deg field of view fills half; a few
/// firings between two split crossings (azimuths jumping half a turn) are no revolution.
inline constexpr double kMinCompleteFill = 0.25;

/// One return's grid; every vector has rings * columns cells (xyz: 3 per cell), row-major.
struct ReturnGrid {
  std::vector<float> xyz_m;  ///< sensor frame, NaN where invalid
  std::vector<uint8_t> valid;
  std::vector<uint8_t> intensity;
  std::vector<uint16_t> raw_distance;  ///< sensor units, 0 where invalid
  std::vector<uint16_t> azimuth_cdeg;  ///< encoder azimuth of the slot, kNoAzimuth if no firing
  std::vector<int64_t> stamp_ns;       ///< per point, 0 if no firing reached the cell
  // What some sensors measure besides (empty where the sensor has none; Ouster has them):
  std::vector<uint32_t> range_mm;  ///< range as the sensor reports it, mm (0: no return)
  std::vector<uint16_t> signal;    ///< signal photons (Ouster)
  std::vector<uint16_t> near_ir;   ///< near-infrared ambient photons (Ouster; first return only)

  void resize(size_t cells);
  size_t bytes() const;  ///< what the grid's vectors hold
};

struct Frame {
  std::string sensor;
  int64_t index = 0;  ///< 0, 1, ... in stream order
  int rings = 0, columns = 0;
  int32_t split_cdeg = 0;  ///< split azimuth, 0.01 deg
  int32_t column_step_cdeg = 0;
  int64_t stamp_ns = 0;      ///< time of the first firing stored
  int64_t end_stamp_ns = 0;  ///< time of the last firing stored
  std::string stamp_source;  ///< "sensor" (clock in the packet) or "capture" (pcap/receive time)
  std::vector<uint8_t> channel_of_ring;
  std::shared_ptr<const Calibration> calibration;
  ReturnGrid first;
  std::optional<ReturnGrid> second;  ///< dual return: the other return
  // bookkeeping
  int64_t firings = 0;      ///< firings stored
  int64_t collisions = 0;   ///< firings that fell in an occupied column (nearest-centre kept)
  int64_t duplicates = 0;   ///< identical firings seen twice (dropped)
  int64_t gap_firings = 0;  ///< firings missing inside the frame (estimated from azimuth jumps)
  int64_t convert_ns = 0;   ///< time the conversion stage took for this frame
  /// A whole revolution: it began at the split (its first firing within one column of it, or
  /// the previous frame ended there), ended at it (crossing it, or reaching its last column
  /// when the stream ends) and its firings fill at least kMinCompleteFill of the columns.
  /// Partial first and last frames are delivered too, complete = false (the assembler decides);
  /// a frame made from a whole cloud (organize, a test) is complete.
  bool complete = true;

  size_t cells() const { return static_cast<size_t>(rings) * static_cast<size_t>(columns); }
  size_t bytes() const { return first.bytes() + (second ? second->bytes() : 0); }
  int64_t valid_points() const;
};

/// What the odometry and the frame cache read of a frame, without owning it: the first
/// return's points, valid marks and stamps, and the frame's own fields. A caller's arrays
/// (the Python bindings') are read where they are, not copied into a Frame first.
struct FrameView {
  int64_t index = 0;
  int rings = 0, columns = 0;
  int64_t stamp_ns = 0, end_stamp_ns = 0;
  bool complete = true;
  const float* xyz_m = nullptr;            ///< 3 per cell
  const uint8_t* valid = nullptr;          ///< per cell
  const int64_t* cell_stamp_ns = nullptr;  ///< per cell, 0 if no firing reached it
  bool shaped = false;  ///< the arrays hold rings x columns cells, rings and columns > 0

  FrameView() = default;
  FrameView(const Frame& f)  // NOLINT: implicit, a Frame is viewed wherever a view is read
      : index(f.index),
        rings(f.rings),
        columns(f.columns),
        stamp_ns(f.stamp_ns),
        end_stamp_ns(f.end_stamp_ns),
        complete(f.complete),
        xyz_m(f.first.xyz_m.data()),
        valid(f.first.valid.data()),
        cell_stamp_ns(f.first.stamp_ns.data()),
        shaped(f.rings > 0 && f.columns > 0 && f.first.valid.size() == f.cells() &&
               f.first.xyz_m.size() == 3 * f.cells() && f.first.stamp_ns.size() == f.cells()) {}
  size_t cells() const { return static_cast<size_t>(rings) * static_cast<size_t>(columns); }
  bool any_valid() const;  ///< a valid cell (needs shaped); stops at the first
};

}  // namespace lidarnn
