#include "lidarnn/sensors/ouster/ouster.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include <sys/stat.h>

#include "lidarnn/error.hpp"

namespace lidarnn {

namespace {

inline uint32_t le16(const uint8_t* p) { return p[0] | (uint32_t{p[1]} << 8); }
inline uint32_t le32(const uint8_t* p) {
  return p[0] | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
}
inline uint64_t le64(const uint8_t* p) { return le32(p) | (uint64_t{le32(p + 4)} << 32); }

std::shared_ptr<Calibration> calibration_of(const ouster::Metadata& m) {
  auto cal = std::make_shared<Calibration>();
  cal->vertical_deg = m.beam_altitude_deg;
  cal->horizontal_deg = m.beam_azimuth_deg;  // added to the (clockwise) encoder azimuth
  cal->distance_resolution_m = 0.001;
  cal->rx_m = m.lidar_origin_to_beam_origin_mm / 1000.0;
  cal->rz_m = m.lidar_to_sensor_transform[11] / 1000.0;
  cal->source = "file:" + m.path;
  return cal;
}

// "1024x10" -> 600 rpm; 600 when the mode does not say
double rpm_of(const std::string& lidar_mode) {
  const size_t x = lidar_mode.find('x');
  if (x == std::string::npos) return 600;
  const double hz = std::atof(lidar_mode.c_str() + x + 1);
  return hz > 0 && hz <= 100 ? 60 * hz : 600;
}

bool regular_file(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

}  // namespace

// ---- the geometry ----

namespace ouster {

// The cells, and ouster-sdk's make_xyz_lut (ouster_client lidar_scan.cpp) per destaggered cell:
// a point is range x direction + offset, both in the sensor frame, the range in mm, x y z in m.
Geometry::Geometry(const Metadata& m, const Calibration& cal)
    : w(m.columns_per_frame), h(m.beams()) {
  const std::vector<uint8_t> ring = cal.ring_of_channel();
  channel_of_ring.resize(h);
  for (int b = 0; b < h; ++b) {
    channel_of_ring[ring[b]] = static_cast<uint8_t>(b);
    row_base.push_back(static_cast<uint32_t>(ring[b]) * w);
    shift.push_back(((m.pixel_shift_by_row[b] % w) + w) % w);
  }
  // a measurement id's encoder azimuth, clockwise from the sensor frame's x axis: the lidar
  // frame's (360 deg x mid / w) turned by lidar_to_sensor_transform's yaw
  const auto& t = m.lidar_to_sensor_transform;
  const double yaw_cdeg = std::atan2(t[4], t[0]) * 18000.0 / M_PI;
  for (int mid = 0; mid < w; ++mid) {
    const long a = std::lround(36000.0 * mid / w - yaw_cdeg);
    azimuth_cdeg.push_back(static_cast<uint16_t>(((a % 36000) + 36000) % 36000));
  }
  const auto& b2l = m.beam_to_lidar_transform;
  const double bx = b2l[3], bz = b2l[11];
  const double origin_mm = bz != 0 ? std::hypot(bx, bz) : bx;
  dir.assign(3 * static_cast<size_t>(w) * h, 0);
  off.assign(dir.size(), 0);
  // cos / sin of the encoder angle per column and of the beam angles per beam; the sum's by
  // the angle-sum identities (a few 1e-16 from evaluating cos(enc + az) directly)
  std::vector<double> ce(w), se(w);
  for (int mid = 0; mid < w; ++mid) {
    const double enc = 2.0 * M_PI - mid * (2.0 * M_PI / w);
    ce[mid] = std::cos(enc);
    se[mid] = std::sin(enc);
  }
  const double deg = M_PI / 180.0;
  for (int b = 0; b < h; ++b) {
    const double az = -m.beam_azimuth_deg[b] * deg, alt = m.beam_altitude_deg[b] * deg;
    const double ca = std::cos(az), sa = std::sin(az), cl = std::cos(alt), sl = std::sin(alt);
    for (int mid = 0; mid < w; ++mid) {
      const double d[3] = {(ce[mid] * ca - se[mid] * sa) * cl, (se[mid] * ca + ce[mid] * sa) * cl,
                           sl};
      const double o[3] = {ce[mid] * bx - d[0] * origin_mm, se[mid] * bx - d[1] * origin_mm,
                           -d[2] * origin_mm + bz};
      const size_t c = cell(b, mid);
      for (int k = 0; k < 3; ++k) {
        const double* r = &t[4 * k];
        dir[3 * c + k] = (r[0] * d[0] + r[1] * d[1] + r[2] * d[2]) * 0.001;
        off[3 * c + k] = (r[0] * o[0] + r[1] * o[1] + r[2] * o[2] + r[3]) * 0.001;
      }
    }
  }
}

}  // namespace ouster

// ---- the frame builder ----

OusterFrames::OusterFrames(std::shared_ptr<const ouster::Metadata> meta,
                           std::shared_ptr<const ouster::Geometry> geo,
                           std::shared_ptr<const Calibration> cal, const AssemblerConfig& cfg,
                           const DecoderOptions& opt)
    : meta_(std::move(meta)),
      geo_(std::move(geo)),
      layout_(ouster::layout_of(meta_->profile)),
      cfg_(cfg),
      min_range_mm_(opt.min_range_m * 1000.0),
      max_range_mm_(opt.max_range_m * 1000.0),
      capture_time_(opt.time_source == "capture"),
      w_(meta_->columns_per_frame),
      h_(meta_->beams()) {
  cfg_.calibration = std::move(cal);
}

void OusterFrames::start(uint32_t frame_id) {
  cur_ = std::make_unique<Frame>();
  Frame& f = *cur_;
  f.sensor = cfg_.sensor;
  f.index = next_index_++;
  f.rings = h_;
  f.columns = w_;
  f.split_cdeg = geo_->azimuth_cdeg[0];  // column 0 holds measurement id 0 (destaggered)
  f.column_step_cdeg = static_cast<int32_t>(std::lround(36000.0 / w_));
  f.stamp_source = cfg_.stamp_source;
  f.calibration = cfg_.calibration;
  f.channel_of_ring = geo_->channel_of_ring;
  auto grid = [&](ReturnGrid& g, int r) {
    g.resize(f.cells());
    g.range_mm.assign(f.cells(), 0);
    if (layout_.signal_at[r] >= 0) g.signal.assign(f.cells(), 0);
    if (layout_.near_ir_at >= 0 && r == 0) g.near_ir.assign(f.cells(), 0);
  };
  grid(f.first, 0);
  if (layout_.returns == 2) grid(f.second.emplace(), 1);
  f.stamp_ns = std::numeric_limits<int64_t>::max();
  frame_id_ = frame_id;
  seen_.assign(w_, 0);
  col_stamp_.assign(w_, 0);
  last_mid_ = -1;
}

// The packet's columns are checked one by one, then stored together beam by beam: a beam's
// columns are neighbours in its row, so the stores run along rows, not down the 4 KB-strided
// columns (which thrash the cache sets).
void OusterFrames::add_packet(const Packet& p, int columns) {
  const uint8_t* d = p.data;
  const int col_bytes = layout_.column_bytes(h_);
  const uint8_t* col0 = d + layout_.packet_header;
  const uint32_t packet_frame = layout_.fusa ? le32(d + 4) : le16(d + 2);
  const int64_t first_ts = static_cast<int64_t>(le64(col0));
  run_.clear();
  for (int c = 0; c < columns; ++c) {
    const uint8_t* col = col0 + static_cast<size_t>(c) * col_bytes;
    const uint32_t frame_id = layout_.legacy ? le16(col + 10) : packet_frame;
    if (!cur_ || frame_id != frame_id_) {
      if (any_closed_ && frame_id == closed_frame_id_ && cur_) {
        counters_["late_firings_dropped"] += 1;  // a column of the frame already closed
        continue;
      }
      store_columns();
      close();
      start(frame_id);
    }
    const int64_t ts = static_cast<int64_t>(le64(col));
    const int mid = accept_column(col, capture_time_ ? p.capture_ns + (ts - first_ts) : ts);
    if (mid >= 0) run_.push_back({col + layout_.column_header, mid});
  }
  store_columns();
}

// The column's measurement id if it is to be stored (its time noted), else -1 (counted).
int OusterFrames::accept_column(const uint8_t* col, int64_t stamp_ns) {
  const int mid = static_cast<int>(le16(col + 8));
  const uint32_t status = layout_.legacy
                              ? le32(col + layout_.column_bytes(h_) - layout_.column_footer)
                              : le16(col + 10);
  if (mid >= w_) {
    counters_["ouster_bad_measurement_id"] += 1;
    return -1;
  }
  if (!(status & 1)) {  // no data in this column: inside the window a warning, outside normal
    if (mid >= meta_->column_window[0] && mid <= meta_->column_window[1])
      counters_["ouster_invalid_columns"] += 1;
    return -1;
  }
  if (seen_[mid]) {
    cur_->duplicates += 1;
    counters_["duplicate_firings"] += 1;
    return -1;
  }
  if (mid < last_mid_)
    counters_["reordered_firings"] += 1;  // stored at its measurement id all the same
  else
    last_mid_ = mid;
  seen_[mid] = 1;
  Frame& f = *cur_;
  f.firings += 1;
  f.stamp_ns = std::min(f.stamp_ns, stamp_ns);
  f.end_stamp_ns = std::max(f.end_stamp_ns, stamp_ns);
  col_stamp_[mid] = stamp_ns;  // the cells take it when the frame closes (convert)
  return mid;
}

namespace {

// One field of one beam over the accepted columns: read(pixel) stored at the beam's cells.
template <class T, class Read>
void store_field(T* grid, const std::vector<OusterFrames::Accepted>& run, size_t at, uint32_t row,
                 int shift, int w, Read read) {
  for (const OusterFrames::Accepted& a : run) {
    int col = a.mid + shift;
    col -= col >= w ? w : 0;
    grid[row + static_cast<uint32_t>(col)] = static_cast<T>(read(a.pixels + at));
  }
}

}  // namespace

void OusterFrames::store_columns() {
  if (run_.empty()) return;
  const ouster::Layout& l = layout_;
  const ouster::Geometry& geo = *geo_;
  const int w = w_;
  const uint32_t mask = l.range_mask, scale = static_cast<uint32_t>(l.range_scale);
  const uint32_t nir_scale = static_cast<uint32_t>(l.near_ir_scale);
  for (int b = 0; b < h_; ++b) {
    const size_t px = static_cast<size_t>(b) * l.pixel_bytes;
    const uint32_t row = geo.row_base[b];
    const int shift = geo.shift[b];
    for (int r = 0; r < l.returns; ++r) {
      ReturnGrid& g = r == 0 ? cur_->first : *cur_->second;
      const size_t ra = px + l.range_at[r];
      if (l.range_bytes == 4)
        store_field(g.range_mm.data(), run_, ra, row, shift, w,
                    [=](const uint8_t* q) { return (le32(q) & mask) * scale; });
      else
        store_field(g.range_mm.data(), run_, ra, row, shift, w,
                    [=](const uint8_t* q) { return (le16(q) & mask) * scale; });
      store_field(g.intensity.data(), run_, px + l.reflectivity_at[r], row, shift, w,
                  [](const uint8_t* q) { return *q; });
      if (l.signal_at[r] >= 0)
        store_field(g.signal.data(), run_, px + l.signal_at[r], row, shift, w, le16);
    }
    if (l.near_ir_at >= 0 && l.near_ir_bytes == 2)
      store_field(cur_->first.near_ir.data(), run_, px + l.near_ir_at, row, shift, w, le16);
    else if (l.near_ir_at >= 0)
      store_field(cur_->first.near_ir.data(), run_, px + l.near_ir_at, row, shift, w,
                  [=](const uint8_t* q) { return *q * nir_scale; });
  }
  run_.clear();
}

void OusterFrames::close() {
  if (!cur_) return;
  Frame& f = *cur_;
  if (f.firings > 0) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto first = std::find(seen_.begin(), seen_.end(), 1) - seen_.begin();
    const auto last = seen_.rend() - std::find(seen_.rbegin(), seen_.rend(), 1) - 1;
    const int64_t inside = last - first + 1;
    f.gap_firings = inside - f.firings;  // missing between the first and the last column seen
    const int lo = meta_->column_window[0], hi = meta_->column_window[1];
    const int64_t window = hi >= lo ? hi - lo + 1 : w_ - lo + hi + 1;
    f.complete = seen_[lo] && seen_[hi] && f.firings >= kMinCompleteFill * window;
    convert(f.first);
    if (f.second) convert(*f.second);
    f.convert_ns =
        std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - t0)
            .count();
    counters_["frames"] += 1;
    counters_["complete_frames"] += f.complete;
    counters_["gap_firings"] += f.gap_firings;
    ready_.push_back(std::move(f));
  }
  closed_frame_id_ = frame_id_;
  any_closed_ = true;
  cur_.reset();
}

// The conversion stage, row by row (sequential stores): every cell a column reached gets its
// column's time and azimuth and, with a range inside the gate, range x direction + offset.
void OusterFrames::convert(ReturnGrid& g) {
  const ouster::Geometry& geo = *geo_;
  const int w = w_;
  const double* dir = geo.dir.data();
  const double* off = geo.off.data();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const double lo = min_range_mm_, hi = max_range_mm_ > 0 ? max_range_mm_ : 1e300;
  for (int row = 0; row < h_; ++row) {
    const int shift = geo.shift[geo.channel_of_ring[row]];
    for (int c = 0; c < w; ++c) {
      int mid = c - shift;
      mid += mid < 0 ? w : 0;
      if (!seen_[mid]) continue;
      const size_t cell = static_cast<size_t>(row) * w + c;
      g.azimuth_cdeg[cell] = geo.azimuth_cdeg[mid];
      g.stamp_ns[cell] = col_stamp_[mid];
      const double r = g.range_mm[cell];
      const bool in_gate = r > 0 && r >= lo && r <= hi;
      g.valid[cell] = in_gate;
      g.raw_distance[cell] = static_cast<uint16_t>(std::min<uint32_t>(g.range_mm[cell], 0xFFFF));
      float* o = &g.xyz_m[3 * cell];
      for (int k = 0; k < 3; ++k)
        o[k] = in_gate ? static_cast<float>(r * dir[3 * cell + k] + off[3 * cell + k]) : nan;
    }
  }
}

Frame OusterFrames::pop() {
  Frame f = std::move(ready_.front());
  ready_.pop_front();
  return f;
}

// ---- the decoder ----

OusterDecoder::OusterDecoder(const DecoderOptions& opt) : opt_(opt) {
  if (opt.metadata.empty())
    throw Error(
        "ouster: the sensor metadata JSON is needed (metadata=FILE, --metadata FILE, or the "
        "capture's name with .json beside it)");
  meta_ = std::make_shared<const ouster::Metadata>(ouster::read_metadata(opt.metadata));
  cal_ = calibration_of(*meta_);
  geo_ = std::make_shared<const ouster::Geometry>(*meta_, *cal_);
  rpm_ = rpm_of(meta_->lidar_mode);
}

int OusterDecoder::column_step_cdeg() const {
  return static_cast<int>(std::lround(36000.0 / meta_->columns_per_frame));
}

std::string OusterDecoder::return_mode() const {
  return ouster::layout_of(meta_->profile).returns == 2 ? "dual" : "strongest";
}

std::unique_ptr<FrameBuilder> OusterDecoder::make_frame_builder(const AssemblerConfig& cfg) const {
  return std::make_unique<OusterFrames>(meta_, geo_, cal_, cfg, opt_);
}

bool OusterDecoder::packet_type_ok(const uint8_t* d) const {
  const ouster::Layout& l = ouster::layout_of(meta_->profile);
  if (l.legacy) return true;              // no packet header
  return (l.fusa ? d[0] : le16(d)) == 1;  // 1: lidar data
}

// Whole columns of a lidar packet: all of them for a packet of the metadata's size; those that
// a truncated one still holds (counted); 0 for a packet of another shape (counted, with a hint
// when its size is that of another profile, beam count or columns per packet).
int OusterDecoder::whole_columns(const Packet& pkt) {
  const ouster::Layout& l = ouster::layout_of(meta_->profile);
  const size_t want = static_cast<size_t>(meta_->packet_bytes());
  if (pkt.size == want) return meta_->columns_per_packet;
  for (ouster::Profile p :
       {ouster::Profile::kLegacy, ouster::Profile::kRng19Rfl8Sig16Nir16,
        ouster::Profile::kRng19Rfl8Sig16Nir16Dual, ouster::Profile::kRng15Rfl8Nir8,
        ouster::Profile::kFusaRng15Rfl8Nir8Dual})
    for (int beams : {16, 32, 64, 128})
      for (int cols : {8, 16, 32, 64})
        if (static_cast<size_t>(ouster::layout_of(p).packet_bytes(beams, cols)) == pkt.size) {
          warn("ouster_packet_size_mismatch");
          warn(std::string("ouster_packets_fit_") + ouster::profile_name(p) + "_" +
               std::to_string(beams) + "_beams_" + std::to_string(cols) + "_columns");
          return 0;
        }
  const size_t whole = pkt.size > static_cast<size_t>(l.packet_header)
                           ? (pkt.size - l.packet_header) / l.column_bytes(meta_->beams())
                           : 0;
  if (pkt.size < want && whole > 0) {
    warn("ouster_truncated_packets");
    return static_cast<int>(whole);
  }
  warn("ouster_packet_size_mismatch");
  return 0;
}

PacketKind OusterDecoder::feed(const Packet& pkt, FiringSink& sink) {
  if (pkt.size == ouster::kImuPacketBytes) return PacketKind::kInfo;  // IMU
  const int columns = whole_columns(pkt);
  if (columns == 0) return PacketKind::kMalformed;
  if (!packet_type_ok(pkt.data)) {
    warn("ouster_bad_packet_type");
    return PacketKind::kMalformed;
  }
  if (auto* frames = dynamic_cast<OusterFrames*>(&sink)) frames->add_packet(pkt, columns);
  return PacketKind::kData;
}

// Ouster packets carry no magic: the decoder is chosen by its metadata (reader.cpp).
SensorEntry ouster_sensor_entry() {
  return {"ouster",
          "Ouster OS-0/OS-1/OS-2, 16-128 beams (needs the sensor metadata JSON)",
          7502,
          7503,
          [](const uint8_t*, size_t) { return false; },
          [](const DecoderOptions& o) -> std::unique_ptr<Decoder> {
            return std::make_unique<OusterDecoder>(o);
          }};
}

std::string ouster_metadata_beside(const std::string& capture) {
  const size_t slash = capture.find_last_of('/');
  const size_t dot = capture.find_last_of('.');
  const std::string stem = dot != std::string::npos && (slash == std::string::npos || dot > slash)
                               ? capture.substr(0, dot)
                               : capture;
  const std::string json = stem + ".json";
  if (!regular_file(json)) return "";
  std::ifstream in(json, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return ouster::looks_like_metadata(s.str()) ? json : "";
}

}  // namespace lidarnn
