// The hardware twin's front end (paper §II-A/B): the coordinate converter and the pose
// transform as the RTL computes them (hw/rtl/coord_convert.v, pose_transform.v), the storage of
// a frame as a base (storage order, first_at), the frame's queries, and the whole chain
// converter -> transform -> NN array as one cycle-accurate model (hw/rtl/lidarnn_top.v).
// The arithmetic is fixed/formats.hpp's, unchanged.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "lidarnn/convert/tables.hpp"
#include "lidarnn/fixed/formats.hpp"
#include "lidarnn/hw/array_model.hpp"

namespace lidarnn::hw {

inline constexpr int kConvertLatency = 6;    ///< cycles, coord_convert.v (the paper: 3)
inline constexpr int kTransformLatency = 4;  ///< cycles, pose_transform.v

/// A frame's raw grid (row-major rings x columns), as the decoder stores it.
struct FrameRaw {
  int rings = 0, columns = 0;
  const uint16_t* raw = nullptr;      ///< raw distance, sensor units
  const uint16_t* az_cdeg = nullptr;  ///< encoder azimuth of the slot, 0..35999
  const uint8_t* valid = nullptr;     ///< cell holds a return
  const uint8_t* channel_of_ring = nullptr;
};

/// A rigid pose (row-major 4 x 4, metres) in PoseQ: R * 2^23, t in 1/16 mm, rounded.
/// Throws lidarnn::Error if not finite or beyond the formats.
fixed::PoseQ quantize_pose(const double* T_4x4);

/// One converter input word: the slot of a frame in storage order.
struct ConvertIn {
  uint16_t raw = 0, az_cdeg = 0;
  uint8_t chan = 0;
  bool point = false;  ///< the slot holds a return (invalid slots flow through and are dropped)
  uint32_t qid = 0;    ///< row-major cell index
  uint32_t pos = 0;    ///< storage position (column * rings + ring)
};

/// The frame's slots in storage order (the sensor's output order).
std::vector<ConvertIn> frame_slots(const ConversionTables& t, const FrameRaw& f);

/// fixed::convert with the table look-ups the converter RTL does.
fixed::Xyz32 convert_slot(const ConversionTables& t, const ConvertIn& s);

/// A frame stored as a base: world points in storage order. Its pose quantized by the caller.
BaseStore make_base(const ConversionTables& t, const FrameRaw& f, const fixed::PoseQ& T);

/// The frame's queries (world, storage order, qid = cell, pos = storage position).
std::vector<ArrayQuery> frame_queries(const ConversionTables& t, const FrameRaw& f,
                                      const fixed::PoseQ& T);

/// Cycle-accurate model of lidarnn_top: slots in (valid/ready), converter, transform (one
/// pipeline stalled as a whole while its last stage holds a point the array cannot take),
/// invalid slots dropped, the NN array, results out.
ArrayRun simulate_top(const ArrayParams& p, const std::vector<BaseStore>& bases,
                      const ArrayConfig& c, const ConversionTables& t, const fixed::PoseQ& T,
                      const std::vector<ConvertIn>& slots);

/// $readmemh files of the converter ROMs: chan.hex ({h - 36000, h, sw, cw} per channel),
/// trig.hex ({sin, cos} per 0.01 deg), offs.hex (rx_q, rz_q).
void write_convert_tables(const std::string& dir, const ConversionTables& t);

/// Unit vectors: conv_in.hex + conv_expect.txt ("x y z qid" per point, every slot).
void write_convert_vectors(const std::string& dir, const ConversionTables& t,
                           const std::vector<ConvertIn>& slots);
/// pose.hex (r[9], t[3]) + xf_in.hex + xf_expect.txt
void write_transform_vectors(const std::string& dir, const fixed::PoseQ& T,
                             const std::vector<fixed::Xyz32>& in);
/// top vectors: the array's (cfg, base, first, expect) + tables + pose + slots.hex
void write_top_vectors(const std::string& dir, const ArrayParams& p,
                       const std::vector<BaseStore>& bases, const ArrayConfig& c,
                       const ConversionTables& t, const fixed::PoseQ& T,
                       const std::vector<ConvertIn>& slots, const ArrayRun& expect);

}  // namespace lidarnn::hw
