// The frame cache (paper §II-B, Fig. 2): a fixed byte budget divided into slots, each holding one
// organized frame in scan order, with the paper's marks per slot:
//   All  = the slot is occupied (a frame is being written or kept),
//   Data = the frame is written completely (readers may use it),
//   Base = the frame was selected as a base frame (at most max_bases at a time).
// The slot size follows the first frame's grid (every later frame must have the same grid);
// slots = budget / slot_bytes (at most 2^31 - 1, slot numbers being ints). A slot, its memory and
// its record in the slot table, is created when no existing one is free and reused afterwards:
// what exists follows the frames kept, not the budget (a budget of 2^64 - 1 bytes is fine), and
// allocated_bytes (data and records) <= budget_bytes at all times.
//
// Concurrency: one writer (the decoder side) and any number of readers (the search side).
// A reader pins a slot (Pin, RAII); a slot released while pinned is freed when the last pin
// goes. All bookkeeping is under one mutex; frame data is written only while the slot is All
// without Data, and read only while Data is set and the slot is pinned, so data needs no lock.
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include "lidarnn/frame/frame.hpp"
#include "lidarnn/nn/buffer.hpp"

namespace lidarnn::cache {

enum Mark : uint8_t { kAll = 1, kData = 2, kBase = 4 };

struct CacheConfig {
  size_t budget_bytes = size_t{2} << 30;  ///< 2 GiB, the paper's DDR3 on the KC705
  int max_bases = 5;                      ///< n of the paper
};

/// The user-facing options of CacheConfig (see icp::visit_options).
template <class V>
void visit_options(CacheConfig& c, V&& v) {
  v("cache_bytes", c.budget_bytes, "frame cache budget, bytes (the paper's 2 GiB DDR3)");
  v("max_bases", c.max_bases, "base frames searched (n of the paper), 1..64");
}

/// One frame as stored: sensor-frame points in scan order (row-major ring x column cells).
// The arrays come from the engines' recycled pool (nn/buffer.hpp): a new odometry's slots, made
// at its first frames, were page-faulted in at every new recording of a process.
struct SlotData {
  nn::Buffer<float> xyz_m;  ///< 3 per cell, NaN where invalid
  nn::Buffer<uint8_t> valid;
  nn::Buffer<int32_t> dt_ns;  ///< per cell, time after the frame's stamp_ns (0 if none)
  int64_t frame_index = 0;
  int64_t stamp_ns = 0, end_stamp_ns = 0;
  Eigen::Isometry3d T_world_sensor = Eigen::Isometry3d::Identity();
};

struct CacheStats {
  size_t budget_bytes = 0, slot_bytes = 0, slots = 0;
  size_t allocated_bytes = 0;  ///< slots that exist, data and records (<= budget_bytes)
  size_t slots_created = 0;    ///< slots that exist (<= slots)
  size_t table_bytes = 0;      ///< the slot table: records and the spare room of its doubling
  size_t occupied = 0, bases = 0;
  int64_t written = 0, cleared = 0, bases_dropped = 0, full = 0;  ///< full: writes refused
};

class FrameCache {
 public:
  explicit FrameCache(CacheConfig cfg = {});

  /// Bytes one slot takes for a rings x columns grid (data and bookkeeping: its record in the
  /// slot table included).
  static size_t slot_bytes(int rings, int columns);

  // ---- writer ----
  /// Copies a frame's first return into a free slot and sets All + Data. Returns the slot, or -1
  /// when every slot is occupied or pinned (counted in stats().full). Throws lidarnn::Error if the
  /// grid differs from the cache's or one slot does not fit the budget.
  /// xyz_m (3 per cell, optional) replaces the frame's points, e.g. deskewed ones.
  int write(const FrameView& f, const float* xyz_m = nullptr);
  /// Sets the pose of a written frame (the scan matcher's answer).
  void set_pose(int slot, const Eigen::Isometry3d& T_world_sensor);
  /// Marks a written frame as a base. If that makes more than max_bases, the base farthest from
  /// this one (ties: the oldest) is cleared; returns its slot or -1.
  int mark_base(int slot);
  /// Replaces a written frame's points (3 per cell), e.g. once a deskew motion is known, and
  /// its pose if given (also a base's: its points change with it; the base generation moves on).
  /// Throws lidarnn::Error while the slot is pinned (a reader may be using the old points).
  void replace_points(int slot, const float* xyz_m,
                      const Eigen::Isometry3d* T_world_sensor = nullptr);
  /// Clears the marks and frees the slot (deferred while it is pinned).
  void clear(int slot);

  // ---- readers ----
  class Pin {
   public:
    Pin() = default;
    Pin(Pin&& o) noexcept : cache_(o.cache_), slot_(o.slot_), data_(o.data_) { o.cache_ = nullptr; }
    Pin& operator=(Pin&& o) noexcept;
    Pin(const Pin&) = delete;
    Pin& operator=(const Pin&) = delete;
    ~Pin() { reset(); }
    void reset();
    int slot() const { return slot_; }
    const SlotData& data() const;

   private:
    friend class FrameCache;
    Pin(const FrameCache* c, int s, const SlotData* d) : cache_(c), slot_(s), data_(d) {}
    const FrameCache* cache_ = nullptr;
    int slot_ = -1;
    const SlotData* data_ = nullptr;  // fixed once the slot exists; the table may grow meanwhile
  };
  /// Pins a slot that has Data; throws lidarnn::Error otherwise.
  Pin pin(int slot) const;
  /// Pins every Base slot, oldest frame first.
  std::vector<Pin> pin_bases() const;

  uint8_t marks(int slot) const;
  int rings() const { return rings_; }
  int columns() const { return columns_; }
  int max_bases() const { return cfg_.max_bases; }
  CacheStats stats() const;
  /// Bumped whenever the set of base slots changes (so a searcher knows when to rebuild).
  uint64_t base_generation() const;

 private:
  struct Slot {
    uint8_t marks = 0;
    int pins = 0;
    bool free_when_unpinned = false;
    std::unique_ptr<SlotData> data;  ///< allocated with the slot
  };
  Slot* claim_locked(int& slot);
  void unpin(int slot) const;
  void free_locked(int slot);
  void check_slot(int slot) const;

  CacheConfig cfg_;
  mutable std::mutex mu_;
  mutable std::vector<Slot> slots_;  // the slots created, grown on demand up to max_slots_
  size_t max_slots_ = 0;
  int rings_ = 0, columns_ = 0;
  size_t slot_bytes_ = 0;
  size_t allocated_ = 0;
  uint64_t base_generation_ = 0;
  CacheStats counts_;
};

}  // namespace lidarnn::cache
