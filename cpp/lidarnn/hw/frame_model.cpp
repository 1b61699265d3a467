#include "lidarnn/hw/frame_model.hpp"

#include <cmath>
#include <cstdio>
#include <deque>
#include <fstream>
#include <sys/stat.h>

#include "lidarnn/error.hpp"

namespace lidarnn::hw {

namespace {

std::ofstream open_out(const std::string& dir, const char* name) {
  ::mkdir(dir.c_str(), 0755);
  std::ofstream f(dir + "/" + name);
  if (!f) throw Error("hw vectors: cannot write " + dir + "/" + name);
  return f;
}

// n hex digits of the low 4n bits of v
std::string hx(int64_t v, int digits) {
  const uint64_t mask = digits >= 16 ? ~uint64_t{0} : (uint64_t{1} << (4 * digits)) - 1;
  char buf[32];
  std::snprintf(buf, sizeof buf, "%0*llx", digits,
                static_cast<unsigned long long>(static_cast<uint64_t>(v) & mask));
  return buf;
}

void check_frame(const FrameRaw& f) {
  if (f.rings <= 0 || f.columns <= 0 || !f.raw || !f.az_cdeg || !f.valid || !f.channel_of_ring)
    throw Error("hw frame: empty or incomplete raw grid");
}

}  // namespace

fixed::PoseQ quantize_pose(const double* T) {
  fixed::PoseQ q{};
  for (int i = 0; i < 16; ++i)
    if (!std::isfinite(T[i])) throw Error("hw pose: not finite");
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      const double v = T[4 * r + c];
      if (std::abs(v) > 1.0 + 1e-9) throw Error("hw pose: rotation entry beyond +-1");
      q.r[3 * r + c] = static_cast<int32_t>(std::lround(v * (1 << fixed::kRotFrac)));
    }
    const double t = T[4 * r + 3] * 1000.0 * (1 << fixed::kTransFrac);
    if (std::abs(t) >= 2147483647.0) throw Error("hw pose: translation beyond +-134 km");
    q.t[r] = static_cast<int32_t>(std::lround(t));
  }
  return q;
}

std::vector<ConvertIn> frame_slots(const ConversionTables& t, const FrameRaw& f) {
  check_frame(f);
  std::vector<ConvertIn> out;
  out.reserve(static_cast<size_t>(f.rings) * f.columns);
  for (int col = 0; col < f.columns; ++col)
    for (int ring = 0; ring < f.rings; ++ring) {
      const size_t cell = static_cast<size_t>(ring) * f.columns + col;
      ConvertIn s;
      s.point = f.valid[cell] != 0;
      s.chan = f.channel_of_ring[ring];
      if (s.chan >= t.channels) throw Error("hw frame: channel beyond the calibration");
      s.raw = s.point ? f.raw[cell] : 0;
      s.az_cdeg = f.az_cdeg[cell] < fixed::kAzimuthSteps ? f.az_cdeg[cell] : 0;
      if (s.point && f.az_cdeg[cell] >= fixed::kAzimuthSteps)
        throw Error("hw frame: a valid cell without an azimuth");
      s.qid = static_cast<uint32_t>(cell);
      s.pos = static_cast<uint32_t>(col * f.rings + ring);
      out.push_back(s);
    }
  return out;
}

fixed::Xyz32 convert_slot(const ConversionTables& t, const ConvertIn& s) {
  int th = s.az_cdeg + t.h_cdeg[s.chan];
  if (th >= fixed::kAzimuthSteps) th -= fixed::kAzimuthSteps;
  return fixed::convert(s.raw, t.ch_q[s.chan], t.trig_q[th], t.trig_q[s.az_cdeg], t.rx_q, t.rz_q);
}

BaseStore make_base(const ConversionTables& t, const FrameRaw& f, const fixed::PoseQ& T) {
  const std::vector<ConvertIn> slots = frame_slots(t, f);
  BaseStore b;
  b.first_at.resize(slots.size());
  for (size_t s = 0; s < slots.size(); ++s) {
    b.first_at[s] = static_cast<uint32_t>(b.xyz_mm.size());
    if (!slots[s].point) continue;
    b.xyz_mm.push_back(fixed::transform(T, convert_slot(t, slots[s])));
    b.cell.push_back(slots[s].qid);
  }
  for (uint32_t& v : b.first_at)
    if (v >= b.xyz_mm.size()) v = 0;  // past the last stored point: wrap to the first
  return b;
}

std::vector<ArrayQuery> frame_queries(const ConversionTables& t, const FrameRaw& f,
                                      const fixed::PoseQ& T) {
  std::vector<ArrayQuery> q;
  for (const ConvertIn& s : frame_slots(t, f))
    if (s.point) q.push_back({s.qid, s.pos, fixed::transform(T, convert_slot(t, s))});
  return q;
}

namespace {
// converter + transform: one pipeline of fixed depth under one enable (lidarnn_top.v)
class FrontEnd : public QuerySource {
 public:
  FrontEnd(const std::vector<ArrayQuery>& values, const std::vector<ConvertIn>& slots)
      : slots_(slots), values_(values), stage_(kConvertLatency + kTransformLatency) {}
  bool valid() const override { return stage_.back().occupied && slots_[stage_.back().slot].point; }
  ArrayQuery head() const override { return values_[stage_.back().slot]; }
  void edge(bool q_ready) override {
    if (valid() && !q_ready) return;  // stalled: nothing moves, no slot is taken
    for (size_t k = stage_.size() - 1; k > 0; --k) stage_[k] = stage_[k - 1];
    stage_[0] = {next_ < slots_.size(), next_};
    if (next_ < slots_.size()) ++next_;
  }

 private:
  struct Stage {
    bool occupied = false;
    size_t slot = 0;
  };
  const std::vector<ConvertIn>& slots_;
  const std::vector<ArrayQuery>& values_;  // per slot (meaningful where point)
  std::vector<Stage> stage_;
  size_t next_ = 0;
};
}  // namespace

ArrayRun simulate_top(const ArrayParams& p, const std::vector<BaseStore>& bases,
                      const ArrayConfig& c, const ConversionTables& t, const fixed::PoseQ& T,
                      const std::vector<ConvertIn>& slots) {
  std::vector<ArrayQuery> values(slots.size());
  std::vector<ArrayQuery> q;
  for (size_t i = 0; i < slots.size(); ++i) {
    if (!slots[i].point) continue;
    values[i] = {slots[i].qid, slots[i].pos, fixed::transform(T, convert_slot(t, slots[i]))};
    q.push_back(values[i]);
  }
  check_inputs(p, bases, c, q);
  FrontEnd fe(values, slots);
  return simulate_array(p, bases, c, q.size(), fe);
}

void write_convert_tables(const std::string& dir, const ConversionTables& t) {
  {
    // {hm s20, h u16, sw s28, cw s28}: nibble-aligned fields, 23 hex digits
    std::ofstream f = open_out(dir, "chan.hex");
    for (int c = 0; c < t.channels; ++c) {
      const int64_t h = t.h_cdeg[c];
      f << hx(h - fixed::kAzimuthSteps, 5) << hx(h, 4) << hx(t.ch_q[c].sw, 7) << hx(t.ch_q[c].cw, 7)
        << "\n";
    }
  }
  {
    std::ofstream f = open_out(dir, "trig.hex");  // {sin s24, cos s24}
    for (const fixed::TrigCoef& v : t.trig_q) f << hx(v.sin_q, 6) << hx(v.cos_q, 6) << "\n";
  }
  {
    std::ofstream f = open_out(dir, "offs.hex");
    f << hx(t.rx_q, 8) << "\n" << hx(t.rz_q, 8) << "\n";
  }
}

namespace {
// slot word {point 4, qid 16, pos 16, chan 8, az 16, raw 16}: 19 hex digits
std::string slot_word(const ConvertIn& s) {
  return hx(s.point ? 1 : 0, 1) + hx(s.qid, 4) + hx(s.pos, 4) + hx(s.chan, 2) + hx(s.az_cdeg, 4) +
         hx(s.raw, 4);
}
void write_pose(const std::string& dir, const fixed::PoseQ& T) {
  std::ofstream f = open_out(dir, "pose.hex");
  for (int i = 0; i < 9; ++i) f << hx(T.r[i], 8) << "\n";
  for (int i = 0; i < 3; ++i) f << hx(T.t[i], 8) << "\n";
}
}  // namespace

void write_convert_vectors(const std::string& dir, const ConversionTables& t,
                           const std::vector<ConvertIn>& slots) {
  write_convert_tables(dir, t);
  std::ofstream in = open_out(dir, "conv_in.hex");
  std::ofstream ex = open_out(dir, "conv_expect.txt");
  for (const ConvertIn& s : slots) {
    in << slot_word(s) << "\n";
    const fixed::Xyz32 p = convert_slot(t, s);
    ex << p.x << " " << p.y << " " << p.z << " " << s.qid << " " << (s.point ? 1 : 0) << "\n";
  }
  std::ofstream n = open_out(dir, "count.hex");
  n << hx(static_cast<int64_t>(slots.size()), 8) << "\n";
}

void write_transform_vectors(const std::string& dir, const fixed::PoseQ& T,
                             const std::vector<fixed::Xyz32>& in) {
  write_pose(dir, T);
  std::ofstream fi = open_out(dir, "xf_in.hex");
  std::ofstream ex = open_out(dir, "xf_expect.txt");
  for (const fixed::Xyz32& p : in) {
    fi << hx(p.z, 8) << hx(p.y, 8) << hx(p.x, 8) << "\n";
    const fixed::Xyz32 o = fixed::transform(T, p);
    ex << o.x << " " << o.y << " " << o.z << "\n";
  }
  std::ofstream n = open_out(dir, "count.hex");
  n << hx(static_cast<int64_t>(in.size()), 8) << "\n";
}

void write_top_vectors(const std::string& dir, const ArrayParams& p,
                       const std::vector<BaseStore>& bases, const ArrayConfig& c,
                       const ConversionTables& t, const fixed::PoseQ& T,
                       const std::vector<ConvertIn>& slots, const ArrayRun& expect) {
  write_array_vectors(dir, p, bases, c, {}, expect);
  write_convert_tables(dir, t);
  write_pose(dir, T);
  std::ofstream f = open_out(dir, "slots.hex");
  for (const ConvertIn& s : slots) f << slot_word(s) << "\n";
  std::ofstream n = open_out(dir, "count.hex");
  n << hx(static_cast<int64_t>(slots.size()), 8) << "\n"
    << hx(static_cast<int64_t>(expect.results.size()), 8) << "\n";
}

}  // namespace lidarnn::hw
