// The hardware twin's NN array (paper §II-B/C): a cycle-accurate integer model of the
// RTL in hw/rtl/nn_array.v, and the functional integer paper search it must agree with.
//
// Architecture (one row = one "query entry" of the paper's i x k array):
//   * i rows (default 20), each holds one query and k lanes (default 10). Lane l serves base
//     l / R, R = k / bases lanes per base, so a row computes R rounds of the paper's round-robin
//     walk over all bases per cycle ("the bases polled in parallel").
//   * The walk is the paper engine's (cpp/lidarnn/nn/paper_search.cpp), in integers: base b is
//     walked in storage order from the query's start (first_at[pos]), one candidate per base per
//     round; the first round holding a candidate with sq_dist_mm2 <= nnt_mm2 is the hit round
//     t_h; candidates of rounds < t_h + 1 + L are kept, later ones are not computed (or masked
//     when already in flight). No hit: every base is walked once entirely.
//   * The result is the minimum of the key (sq_dist_mm2, base, cell): ties go to the lowest
//     (base, cell), as every engine's. computations = candidates kept.
//   * Stream interfaces: queries in (valid/ready) through a FIFO; start look-up (first_at) as
//     the query leaves the FIFO; dispatch to the lowest-index idle row; results through a FIFO
//     out (valid/ready), the lowest-index finished row first.
// The model is written register by register as the RTL is (next state from current state, then
// commit), so cycle counts match exactly; hw tests compare both bit for bit.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "lidarnn/fixed/formats.hpp"

namespace lidarnn::hw {

/// Elaboration parameters of nn_array (checked the same way in the RTL).
struct ArrayParams {
  int rows = 20;        ///< i: queries in flight
  int lanes = 10;       ///< k: candidates per row per cycle
  int bases = 5;        ///< base frames; lanes % bases == 0
  int qfifo_depth = 8;  ///< query FIFO entries (power of two)
  int rfifo_depth = 8;  ///< result FIFO entries (power of two)
  int addr_bits = 16;   ///< points per base, storage positions and query ids < 2^addr_bits

  int rounds_per_cycle() const { return lanes / bases; }
  int base_bits() const;  ///< bits of a base index (at least 1)
  /// Throws lidarnn::Error naming the offending parameter.
  void check() const;
};

/// Cycles from a group's issue to the running minimum (issue register .. best register).
inline constexpr int kArrayPipeDepth = 12;

/// One base as stored in memory (the paper's DDR, a behavioural model in the test bench).
struct BaseStore {
  std::vector<fixed::Xyz32> xyz_mm;  ///< world frame, storage order
  std::vector<uint32_t> cell;        ///< row-major cell index of each stored point
  std::vector<uint32_t> first_at;    ///< storage position -> first stored point at or after it
};

/// Run-time configuration (static during a frame).
struct ArrayConfig {
  bool nnt_enable = true;  ///< false: no early stop (the paper's worst case, brute force)
  uint64_t nnt_mm2 = 0;    ///< hit: sq_dist_mm2 <= nnt_mm2
  int lookahead = 50;      ///< rounds after the hit round (paper: "the following 50")
  int ready_period = 0;    ///< test bench: result ready low every ready_period-th cycle (0: never)
};

struct ArrayQuery {
  uint32_t qid = 0;  ///< returned with the result (the cell index for frame queries)
  uint32_t pos = 0;  ///< storage position the walk starts at in every base
  fixed::Xyz32 p_mm{0, 0, 0};
};

struct ArrayResult {
  uint32_t qid = 0;
  bool found = false;
  uint64_t sq_dist_mm2 = 0;
  uint32_t base = 0, cell = 0;
  uint32_t computations = 0;
  uint64_t cycle = 0;  ///< cycle of the output handshake (0 = first cycle after reset)
  friend bool operator==(const ArrayResult& a, const ArrayResult& b) {
    return a.qid == b.qid && a.found == b.found && a.sq_dist_mm2 == b.sq_dist_mm2 &&
           a.base == b.base && a.cell == b.cell && a.computations == b.computations &&
           a.cycle == b.cycle;
  }
};

struct ArrayRun {
  std::vector<ArrayResult> results;  ///< in output order
  uint64_t cycles = 0;               ///< last output handshake + 1
};

/// Checks params, bases and config against each other (clear lidarnn::Error otherwise).
void check_inputs(const ArrayParams& p, const std::vector<BaseStore>& bases, const ArrayConfig& c,
                  const std::vector<ArrayQuery>& q);

/// Cycle-accurate model of nn_array with its test bench (query source, memory, result sink).
ArrayRun simulate_array(const ArrayParams& p, const std::vector<BaseStore>& bases,
                        const ArrayConfig& c, const std::vector<ArrayQuery>& q);

/// What drives the array's query port, one clock at a time: this cycle's q_valid and q_data,
/// then edge(q_ready) at the clock edge (q_ready as it was during the cycle).
class QuerySource {
 public:
  virtual ~QuerySource() = default;
  virtual bool valid() const = 0;
  virtual ArrayQuery head() const = 0;
  virtual void edge(bool q_ready) = 0;
};

/// The same model fed by any source, until `results` results have left (inputs checked by the
/// caller: check_inputs).
ArrayRun simulate_array(const ArrayParams& p, const std::vector<BaseStore>& bases,
                        const ArrayConfig& c, size_t results, QuerySource& src);

/// The same search without cycles: the integer paper search, one query (cycle = 0).
ArrayResult search_reference(const ArrayParams& p, const std::vector<BaseStore>& bases,
                             const ArrayConfig& c, const ArrayQuery& q);

/// Cycles of brute force (nnt off) for p queries, all rows busy: the paper's t = p n / (i k)
/// plus the stated fill and drain (see array_model.cpp). Exact when p is a multiple of rows and
/// the result sink never stalls.
uint64_t brute_force_cycles(const ArrayParams& p, uint64_t queries, uint64_t max_points);

/// Writes the test bench's $readmemh files into dir: cfg.hex, base.hex, first.hex, query.hex,
/// and expect.txt (the model's results, one line per result, as the bench prints them).
void write_array_vectors(const std::string& dir, const ArrayParams& p,
                         const std::vector<BaseStore>& bases, const ArrayConfig& c,
                         const std::vector<ArrayQuery>& q, const ArrayRun& expect);

/// One result line as the test bench prints it: "qid found d base cell comps cycle".
std::string format_result(const ArrayResult& r);

}  // namespace lidarnn::hw
