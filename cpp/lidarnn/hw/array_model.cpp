// Cycle-accurate model of hw/rtl/nn_array.v. Register banks of one row's pipeline (pipe[k] is
// the bank a group sits in during the k-th cycle after its issue edge):
//   0 A   issue: per-lane address, valid (round < n_b), the rounds t0 + r
//   1 S1  differences sat_diff (memory answered the address combinationally, test bench)
//   2 S2  squares (DSP48E1)            3 S3  dx^2 + dy^2      4 S4  + dz^2 = sq_dist_mm2
//   5 S5  hit flags d <= NNT           6 S6  delay; end_round <- t_hit + L + 1 (first hit only)
//   7 S7  mask round < end_round, key  8..11 T1..T4 minimum tree (10 -> 5 -> 3 -> 2 -> 1)
//   then best <- min(best, T4); computations += the lanes kept (counted in T1..T3, added at
//   T3 -> T4: only the final count is visible, after the token passes T4).
// A row issues one group per cycle while t0 < end_round and t0 < max_n, then one token; the
// token's arrival past T4 finishes the query. Groups issued before the hit's end_round reached
// the issue stage are masked at S7 (they cost cycles, not results).
//
// Fill and drain, per query and row: 1 cycle dispatch -> first issue, 1 token, 11 cycles token
// to T4, 1 cycle finished -> result FIFO, 1 cycle idle -> next dispatch: G + 15 cycles for G
// issued groups. A frame adds 2 cycles (query FIFO and start look-up) and rows - 1 (dispatch
// stagger) once.
#include "lidarnn/hw/array_model.hpp"

#include <algorithm>
#include <array>
#include <cstdio>
#include <fstream>
#include <sys/stat.h>

#include "lidarnn/error.hpp"

namespace lidarnn::hw {

namespace {

constexpr int kDistBits = 36;  // 3 * 131071^2 < 2^36
constexpr int kMaxLanes = 64;

bool pow2(int v) { return v > 0 && (v & (v - 1)) == 0; }

struct Lane {
  uint64_t d = 0;
  uint32_t cell = 0;
  bool lv = false, hl = false;
};

struct Slot {
  enum Kind : uint8_t { kEmpty, kGroup, kToken } kind = kEmpty;
  std::array<Lane, kMaxLanes> lane;
  std::array<uint32_t, kMaxLanes> rd;  // round of lane offset r (t0 + r)
  uint64_t minkey = 0;                 // after the mask (S7)
  uint32_t pc = 0;                     // lanes kept
};

enum State : uint8_t { kIdle, kRun, kDrain, kDone };

struct Row {
  State state = kIdle;
  uint32_t qid = 0;
  fixed::Xyz32 q{0, 0, 0};
  uint32_t t0 = 0, end_round = 0;
  std::vector<uint32_t> j;  // walk pointer per base
  bool hit = false;
  uint64_t best = 0;
  uint32_t comps = 0;
  std::array<Slot, kArrayPipeDepth> pipe;  // ring: pipe_at(k) = pipe[(head + k) % depth]
  int head = 0;
  Slot& at(int k) { return pipe[(head + k) % kArrayPipeDepth]; }
};

struct Fifo {
  std::vector<uint64_t> v;  // indices of payloads
  size_t rd = 0, count = 0;
  explicit Fifo(int depth) : v(static_cast<size_t>(depth)) {}
  bool full() const { return count == v.size(); }
  uint64_t head() const { return v[rd]; }
  void push(uint64_t x) {
    v[(rd + count) % v.size()] = x;
    ++count;
  }
  void pop() {
    rd = (rd + 1) % v.size();
    --count;
  }
};

struct Derived {
  int R = 0, bw = 0, ab = 0;
  uint32_t addr_mask = 0, max_n = 0;
  uint64_t key_max = 0;
  std::vector<uint32_t> n;
};

Derived derive(const ArrayParams& p, const std::vector<BaseStore>& bases) {
  Derived d;
  d.R = p.rounds_per_cycle();
  d.bw = p.base_bits();
  d.ab = p.addr_bits;
  d.addr_mask = (1u << d.ab) - 1;
  d.key_max = (uint64_t{1} << (kDistBits + d.bw + d.ab)) - 1;
  d.n.assign(static_cast<size_t>(p.bases), 0);
  for (size_t b = 0; b < bases.size(); ++b) d.n[b] = static_cast<uint32_t>(bases[b].xyz_mm.size());
  d.max_n = d.n.empty() ? 0 : *std::max_element(d.n.begin(), d.n.end());
  return d;
}

uint64_t make_key(const Derived& dv, uint64_t d, uint32_t b, uint32_t cell) {
  return (d << (dv.bw + dv.ab)) | (uint64_t{b} << dv.ab) | cell;
}

ArrayResult decode(const Derived& dv, uint32_t qid, uint64_t key, uint32_t comps) {
  ArrayResult r;
  r.qid = qid;
  r.found = key != dv.key_max;
  r.sq_dist_mm2 = key >> (dv.bw + dv.ab);
  r.base = static_cast<uint32_t>((key >> dv.ab) & ((1u << dv.bw) - 1));
  r.cell = static_cast<uint32_t>(key & dv.addr_mask);
  r.computations = comps;
  return r;
}

}  // namespace

int ArrayParams::base_bits() const {
  int b = 1;
  while ((1 << b) < bases) ++b;
  return b;
}

void ArrayParams::check() const {
  if (rows < 1 || rows > 64)
    throw Error("hw array: rows must be 1..64, got " + std::to_string(rows));
  if (bases < 1 || bases > 8)
    throw Error("hw array: bases must be 1..8, got " + std::to_string(bases));
  if (lanes < 1 || lanes > 16 || lanes % bases != 0)  // the RTL's tree has 4 levels
    throw Error("hw array: lanes (" + std::to_string(lanes) + ") must be a multiple of bases (" +
                std::to_string(bases) + ") and at most 16");
  if (!pow2(qfifo_depth) || !pow2(rfifo_depth) || qfifo_depth < 2 || rfifo_depth < 2)
    throw Error("hw array: FIFO depths must be powers of two >= 2");
  if (addr_bits < 4 || addr_bits > 16)
    throw Error("hw array: addr_bits must be 4..16, got " + std::to_string(addr_bits));
}

void check_inputs(const ArrayParams& p, const std::vector<BaseStore>& bases, const ArrayConfig& c,
                  const std::vector<ArrayQuery>& q) {
  p.check();
  const uint64_t lim = uint64_t{1} << p.addr_bits;
  if (bases.size() > static_cast<size_t>(p.bases))
    throw Error("hw array: " + std::to_string(bases.size()) + " bases, the array holds " +
                std::to_string(p.bases));
  size_t positions = 0;
  for (size_t b = 0; b < bases.size(); ++b) {
    const BaseStore& s = bases[b];
    if (s.xyz_mm.size() >= lim || s.cell.size() != s.xyz_mm.size())
      throw Error("hw array: base " + std::to_string(b) + " has " +
                  std::to_string(s.xyz_mm.size()) +
                  " points (limit 2^addr_bits - 1) or cells disagree");
    if (b == 0) positions = s.first_at.size();
    if (s.first_at.size() != positions || positions > lim)
      throw Error("hw array: every base needs the same storage positions (< 2^addr_bits)");
    for (uint32_t v : s.cell)
      if (v >= lim) throw Error("hw array: cell index beyond 2^addr_bits");
    for (uint32_t v : s.first_at)
      if (!s.xyz_mm.empty() && v >= s.xyz_mm.size())
        throw Error("hw array: first_at beyond the base");
  }
  const int R = p.rounds_per_cycle();
  if (c.lookahead < R - 1 || c.lookahead >= static_cast<int>(lim) - 1)
    throw Error("hw array: lookahead must be " + std::to_string(R - 1) +
                " .. 2^addr_bits - 2 (a hit's "
                "own cycle is always kept whole), got " +
                std::to_string(c.lookahead));
  if (c.nnt_mm2 >= (uint64_t{1} << kDistBits)) throw Error("hw array: nnt_mm2 beyond 36 bits");
  if (c.ready_period < 0) throw Error("hw array: ready_period must be >= 0");
  for (const ArrayQuery& x : q)
    if (x.qid >= lim || (x.pos >= positions && !bases.empty()))
      throw Error("hw array: query id or storage position out of range");
}

ArrayResult search_reference(const ArrayParams& p, const std::vector<BaseStore>& bases,
                             const ArrayConfig& c, const ArrayQuery& q) {
  const Derived dv = derive(p, bases);
  uint64_t end_round = dv.max_n;
  // hit round: the first round in which any base has a candidate within the NNT
  if (c.nnt_enable)
    for (uint64_t t = 0; t < dv.max_n && end_round == dv.max_n; ++t)
      for (size_t b = 0; b < bases.size(); ++b) {
        if (t >= dv.n[b]) continue;
        const uint32_t j = static_cast<uint32_t>((bases[b].first_at[q.pos] + t) % dv.n[b]);
        if (fixed::sq_dist_mm2(q.p_mm, bases[b].xyz_mm[j]) <= c.nnt_mm2) {
          end_round = std::min<uint64_t>(t + 1 + c.lookahead, dv.max_n);
          break;
        }
      }
  uint64_t best = dv.key_max;
  uint32_t comps = 0;
  for (size_t b = 0; b < bases.size(); ++b)
    for (uint64_t t = 0; t < std::min<uint64_t>(end_round, dv.n[b]); ++t) {
      const uint32_t j = static_cast<uint32_t>((bases[b].first_at[q.pos] + t) % dv.n[b]);
      best = std::min(best, make_key(dv, fixed::sq_dist_mm2(q.p_mm, bases[b].xyz_mm[j]),
                                     static_cast<uint32_t>(b), bases[b].cell[j]));
      ++comps;
    }
  return decode(dv, q.qid, best, comps);
}

namespace {
// the test bench's source: every query as soon as the FIFO takes it
class ListSource : public QuerySource {
 public:
  explicit ListSource(const std::vector<ArrayQuery>& q) : q_(q) {}
  bool valid() const override { return next_ < q_.size(); }
  ArrayQuery head() const override { return q_[next_]; }
  void edge(bool q_ready) override {
    if (valid() && q_ready) ++next_;
  }

 private:
  const std::vector<ArrayQuery>& q_;
  size_t next_ = 0;
};
}  // namespace

ArrayRun simulate_array(const ArrayParams& p, const std::vector<BaseStore>& bases,
                        const ArrayConfig& c, const std::vector<ArrayQuery>& q) {
  check_inputs(p, bases, c, q);
  ListSource src(q);
  return simulate_array(p, bases, c, q.size(), src);
}

namespace {

// One cycle's combinational decisions, from the registers as they are before the clock edge.
struct Decisions {
  bool q_ready = false;  // the query FIFO has room
  bool q_push = false;   // query port handshake: the source's head enters the query FIFO
  bool r_pop = false;    // result port handshake: the result FIFO's head leaves
  int idle = -1;         // lowest-index idle row
  int done = -1;         // lowest-index finished row
  bool disp = false;     // the start look-up's query enters row `idle`
  bool q_pop = false;    // the query FIFO's head moves into the start look-up
  bool grant = false;    // row `done` writes its result into the result FIFO
};

// The array and its test bench, register by register: each cycle decides from the current
// registers, then commits the next state at the edge.
class ArraySim {
 public:
  ArraySim(const ArrayParams& p, const std::vector<BaseStore>& bases, const ArrayConfig& c)
      : p_(p),
        bases_(bases),
        c_(c),
        dv_(derive(p, bases)),
        rows_(static_cast<size_t>(p.rows)),
        qf_(p.qfifo_depth),
        rf_(p.rfifo_depth),
        d1_start_(static_cast<size_t>(p.bases), 0) {
    for (Row& r : rows_) r.j.assign(static_cast<size_t>(p.bases), 0);
  }

  ArrayRun run(size_t n_results, QuerySource& src) {
    ArrayRun run;
    const uint64_t max_cycles = uint64_t{1} << 40;
    for (uint64_t cyc = 0; run.results.size() < n_results; ++cyc) {
      if (cyc > max_cycles) throw Error("hw array model: no progress");
      const Decisions d = decide(cyc, src);
      if (d.r_pop) pop_result(cyc, run);
      if (d.grant) grant_result(d.done);
      for (int i = 0; i < p_.rows; ++i) step_row(rows_[i], i, d);
      step_start_lookup(d);
      if (d.q_push) {
        pushed_.push_back(src.head());
        qf_.push(pushed_.size() - 1);
      }
      src.edge(d.q_ready);
      run.cycles = cyc + 1;
    }
    return run;
  }

 private:
  Decisions decide(uint64_t cyc, const QuerySource& src) const {
    Decisions d;
    d.q_ready = !qf_.full();
    d.q_push = src.valid() && d.q_ready;
    const bool r_ready = !(c_.ready_period > 0 &&
                           cyc % c_.ready_period == static_cast<uint64_t>(c_.ready_period - 1));
    d.r_pop = rf_.count > 0 && r_ready;
    for (int i = 0; i < p_.rows; ++i) {
      if (d.idle < 0 && rows_[i].state == kIdle) d.idle = i;
      if (d.done < 0 && rows_[i].state == kDone) d.done = i;
    }
    d.disp = d1_valid_ && d.idle >= 0;
    d.q_pop = qf_.count > 0 && (!d1_valid_ || d.disp);
    d.grant = d.done >= 0 && !rf_.full();
    return d;
  }

  void pop_result(uint64_t cyc, ArrayRun& run) {
    ArrayResult r = rpay_[rf_.head()];
    r.cycle = cyc;
    run.results.push_back(r);
    rf_.pop();
  }

  void grant_result(int done) {
    const Row& r = rows_[done];
    rpay_.push_back(decode(dv_, r.qid, r.best, r.comps));
    rf_.push(rpay_.size() - 1);
  }

  // One row's edge. Every read sees the pre-edge registers (end_pre), the writes are the next
  // state; the slot references name banks as they are before the shift.
  void step_row(Row& r, int i, const Decisions& d) {
    const uint32_t end_pre = r.end_round;
    if (!r.hit) detect_hit(r, r.at(5));
    Slot& s6 = r.at(6);
    const Slot& s8 = r.at(8);
    if (s8.kind == Slot::kGroup) r.comps += s8.pc;
    const Slot& s11 = r.at(11);
    if (s11.kind == Slot::kGroup) r.best = std::min(r.best, s11.minkey);
    const bool tok_out = s11.kind == Slot::kToken;
    // shift: the last bank leaves, a new bank 0 enters
    r.head = (r.head + kArrayPipeDepth - 1) % kArrayPipeDepth;
    Slot& a = r.at(0);
    a.kind = Slot::kEmpty;
    if (r.state == kRun) {
      if (r.t0 < end_pre && r.t0 < dv_.max_n) {
        issue_group(r, a);
      } else {
        a.kind = Slot::kToken;
        r.state = kDrain;
      }
    } else if (r.state == kDrain && tok_out) {
      r.state = kDone;
    } else if (r.state == kDone && d.grant && d.done == i) {
      r.state = kIdle;
    } else if (r.state == kIdle && d.disp && d.idle == i) {
      dispatch(r);
    }
    // S6 -> S7: the mask reads end_round as it was before this edge; it already holds every
    // hit of the groups ahead, and a hit group's own cycle is whole (lookahead >= R - 1).
    // After the shift, s6 is bank 7.
    if (s6.kind == Slot::kGroup) mask_group(s6, end_pre);
  }

  // S5 -> S6: the first round (lowest r) of the group holding a hit sets end_round.
  void detect_hit(Row& r, const Slot& s5) const {
    if (s5.kind != Slot::kGroup) return;
    const int R = dv_.R;
    for (int rr = 0; rr < R; ++rr) {
      bool h = false;
      for (int b = 0; b < p_.bases; ++b) h = h || s5.lane[b * R + rr].hl;
      if (h) {
        r.end_round = s5.rd[rr] + static_cast<uint32_t>(c_.lookahead) + 1;
        r.hit = true;
        return;
      }
    }
  }

  // Issue stage: rounds t0 .. t0 + R - 1 of every base into bank 0, and the walk pointers on.
  void issue_group(Row& r, Slot& a) const {
    const int R = dv_.R;
    a.kind = Slot::kGroup;
    for (int rr = 0; rr < R; ++rr) a.rd[rr] = r.t0 + static_cast<uint32_t>(rr);
    for (int b = 0; b < p_.bases; ++b) {
      const uint32_t n = dv_.n[b];
      for (int rr = 0; rr < R; ++rr) {
        uint32_t addr = r.j[b] + static_cast<uint32_t>(rr);
        if (addr >= n) addr -= n;
        addr &= dv_.addr_mask;
        fill_lane(a.lane[b * R + rr], r, b, addr, r.t0 + static_cast<uint32_t>(rr) < n);
      }
      uint32_t nj = r.j[b] + static_cast<uint32_t>(R);
      if (nj >= n) nj -= n;
      r.j[b] = nj & dv_.addr_mask;
    }
    r.t0 += static_cast<uint32_t>(R);
  }

  // One lane through S1..S5: the memory answers the address combinationally (test bench).
  void fill_lane(Lane& ln, const Row& r, int b, uint32_t addr, bool valid) const {
    ln.lv = valid;
    ln.hl = false;
    const size_t bi = static_cast<size_t>(b);
    const bool stored = bi < bases_.size() && addr < dv_.n[b];
    if (ln.lv && stored) {
      ln.d = fixed::sq_dist_mm2(r.q, bases_[bi].xyz_mm[addr]);
      ln.cell = bases_[bi].cell[addr];
      ln.hl = c_.nnt_enable && ln.d <= c_.nnt_mm2;
    }
  }

  // The start look-up's query enters an idle row.
  void dispatch(Row& r) const {
    const ArrayQuery& x = pushed_[d1_q_];
    r.state = kRun;
    r.qid = x.qid;
    r.q = x.p_mm;
    r.t0 = 0;
    r.end_round = dv_.max_n;
    for (int b = 0; b < p_.bases; ++b) r.j[b] = d1_start_[b];
    r.hit = false;
    r.best = dv_.key_max;
    r.comps = 0;
  }

  // S7: lanes of rounds before end_round are kept; their minimum key and count.
  void mask_group(Slot& s, uint32_t end_pre) const {
    const int R = dv_.R;
    uint64_t mk = dv_.key_max;
    uint32_t pc = 0;
    for (int l = 0; l < p_.lanes; ++l) {
      const Lane& ln = s.lane[l];
      if (ln.lv && s.rd[l % R] < end_pre) {
        mk = std::min(mk, make_key(dv_, ln.d, static_cast<uint32_t>(l / R), ln.cell));
        ++pc;
      }
    }
    s.minkey = mk;
    s.pc = pc;
  }

  // The query FIFO's head moves into the start look-up register (first_at per base).
  void step_start_lookup(const Decisions& d) {
    if (d.disp) d1_valid_ = false;
    if (!d.q_pop) return;
    d1_valid_ = true;
    d1_q_ = qf_.head();
    const uint32_t pos = pushed_[d1_q_].pos;
    for (int b = 0; b < p_.bases; ++b)
      d1_start_[b] = static_cast<size_t>(b) < bases_.size() && !bases_[b].first_at.empty()
                         ? bases_[b].first_at[pos]
                         : 0;
    qf_.pop();
  }

  const ArrayParams& p_;
  const std::vector<BaseStore>& bases_;
  const ArrayConfig& c_;
  const Derived dv_;
  std::vector<Row> rows_;
  Fifo qf_, rf_;                    // hold indices into pushed_ and rpay_
  std::vector<ArrayResult> rpay_;   // result payloads pushed
  std::vector<ArrayQuery> pushed_;  // every query the FIFO took
  bool d1_valid_ = false;           // start look-up register
  uint64_t d1_q_ = 0;
  std::vector<uint32_t> d1_start_;
};

}  // namespace

ArrayRun simulate_array(const ArrayParams& p, const std::vector<BaseStore>& bases,
                        const ArrayConfig& c, size_t n_results, QuerySource& src) {
  ArraySim sim(p, bases, c);
  return sim.run(n_results, src);
}

uint64_t brute_force_cycles(const ArrayParams& p, uint64_t queries, uint64_t max_points) {
  const uint64_t R = static_cast<uint64_t>(p.rounds_per_cycle());
  const uint64_t G = (max_points + R - 1) / R;
  const uint64_t rows = static_cast<uint64_t>(p.rows);
  const uint64_t M = (queries + rows - 1) / rows;
  return M * (G + 15) + rows + 2;
}

std::string format_result(const ArrayResult& r) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "%u %d %llu %u %u %u %llu", r.qid, r.found ? 1 : 0,
                static_cast<unsigned long long>(r.sq_dist_mm2), r.base, r.cell, r.computations,
                static_cast<unsigned long long>(r.cycle));
  return buf;
}

namespace {
std::ofstream open_out(const std::string& dir, const char* name) {
  std::ofstream f(dir + "/" + name);
  if (!f) throw Error("hw vectors: cannot write " + dir + "/" + name);
  return f;
}
void hex(std::ofstream& f, uint64_t v, int digits) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%0*llx\n", digits, static_cast<unsigned long long>(v));
  f << buf;
}
uint32_t u32(int32_t v) { return static_cast<uint32_t>(v); }
}  // namespace

void write_array_vectors(const std::string& dir, const ArrayParams& p,
                         const std::vector<BaseStore>& bases, const ArrayConfig& c,
                         const std::vector<ArrayQuery>& q, const ArrayRun& expect) {
  check_inputs(p, bases, c, q);
  ::mkdir(dir.c_str(), 0755);
  const Derived dv = derive(p, bases);
  const uint64_t lim = uint64_t{1} << p.addr_bits;
  {  // cfg.hex: nnt_en, nnt_mm2, lookahead, max_n, ready_period, queries, n_b[bases]
    std::ofstream f = open_out(dir, "cfg.hex");
    hex(f, c.nnt_enable ? 1 : 0, 16);
    hex(f, c.nnt_mm2, 16);
    hex(f, static_cast<uint64_t>(c.lookahead), 16);
    hex(f, dv.max_n, 16);
    hex(f, static_cast<uint64_t>(c.ready_period), 16);
    hex(f, q.size(), 16);
    for (int b = 0; b < p.bases; ++b) hex(f, dv.n[b], 16);
  }
  {  // base.hex: word {cell, z, y, x} at b * 2^addr_bits + addr
    std::ofstream f = open_out(dir, "base.hex");
    char buf[80];
    for (size_t b = 0; b < bases.size(); ++b) {
      if (bases[b].xyz_mm.empty()) continue;
      f << "@" << std::hex << b * lim << std::dec << "\n";
      for (size_t j = 0; j < bases[b].xyz_mm.size(); ++j) {
        const fixed::Xyz32& v = bases[b].xyz_mm[j];
        std::snprintf(buf, sizeof buf, "%04x%08x%08x%08x\n", bases[b].cell[j], u32(v.z), u32(v.y),
                      u32(v.x));
        f << buf;
      }
    }
  }
  {  // first.hex: first_at at b * 2^addr_bits + pos
    std::ofstream f = open_out(dir, "first.hex");
    for (size_t b = 0; b < bases.size(); ++b) {
      if (bases[b].first_at.empty()) continue;
      f << "@" << std::hex << b * lim << std::dec << "\n";
      for (uint32_t v : bases[b].first_at) hex(f, v, 4);
    }
  }
  {  // query.hex: {pos, qid, z, y, x}
    std::ofstream f = open_out(dir, "query.hex");
    char buf[80];
    for (const ArrayQuery& x : q) {
      std::snprintf(buf, sizeof buf, "%04x%04x%08x%08x%08x\n", x.pos, x.qid, u32(x.p_mm.z),
                    u32(x.p_mm.y), u32(x.p_mm.x));
      f << buf;
    }
  }
  {
    std::ofstream f = open_out(dir, "expect.txt");
    for (const ArrayResult& r : expect.results) f << format_result(r) << "\n";
  }
}

}  // namespace lidarnn::hw
