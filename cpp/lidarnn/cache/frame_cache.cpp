#include "lidarnn/cache/frame_cache.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "lidarnn/error.hpp"

namespace lidarnn::cache {

FrameCache::FrameCache(CacheConfig cfg) : cfg_(cfg) {
  if (cfg_.max_bases < 1) throw Error("frame cache: max_bases must be >= 1");
  if (cfg_.budget_bytes == 0) throw Error("frame cache: the byte budget must be > 0");
  counts_.budget_bytes = cfg_.budget_bytes;
}

size_t FrameCache::slot_bytes(int rings, int columns) {
  const size_t cells = static_cast<size_t>(rings) * static_cast<size_t>(columns);
  // xyz (12) + valid (1) + dt (4) per cell, plus the slot's records
  return cells * (3 * sizeof(float) + 1 + sizeof(int32_t)) + sizeof(SlotData) + sizeof(Slot);
}

void FrameCache::check_slot(int slot) const {
  if (slot < 0 || static_cast<size_t>(slot) >= slots_.size())
    throw Error("frame cache: no slot " + std::to_string(slot));
}

int FrameCache::write(const FrameView& f, const float* xyz_m) {
  const size_t cells = f.cells();
  if (!f.shaped) throw Error("frame cache: the frame's grid arrays are inconsistent");
  Slot* target = nullptr;
  int slot = -1;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (slot_bytes_ == 0) {  // the first frame fixes the slot geometry
      const size_t bytes = slot_bytes(f.rings, f.columns);
      const size_t n = std::min<size_t>(cfg_.budget_bytes / bytes, std::numeric_limits<int>::max());
      if (n == 0)
        throw Error("frame cache: one " + std::to_string(f.rings) + " x " +
                    std::to_string(f.columns) + " frame (" + std::to_string(bytes) +
                    " bytes) exceeds the budget of " + std::to_string(cfg_.budget_bytes) +
                    " bytes");
      slot_bytes_ = bytes;
      rings_ = f.rings;
      columns_ = f.columns;
      max_slots_ = n;
      counts_.slot_bytes = slot_bytes_;
      counts_.slots = n;
    } else if (f.rings != rings_ || f.columns != columns_) {
      throw Error("frame cache: frame grid " + std::to_string(f.rings) + " x " +
                  std::to_string(f.columns) + " differs from the cache's " +
                  std::to_string(rings_) + " x " + std::to_string(columns_));
    }
    target = claim_locked(slot);
    if (!target) {
      ++counts_.full;
      return -1;
    }
  }
  SlotData& d = *target->data;
  const float* xyz = xyz_m != nullptr ? xyz_m : f.xyz_m;
  d.xyz_m.assign(xyz, xyz + 3 * cells);
  d.valid.assign(f.valid, f.valid + cells);
  d.dt_ns.resize(cells);
  for (size_t i = 0; i < cells; ++i) {
    const int64_t s = f.cell_stamp_ns[i];
    d.dt_ns[i] = s ? static_cast<int32_t>(s - f.stamp_ns) : 0;
  }
  d.frame_index = f.index;
  d.stamp_ns = f.stamp_ns;
  d.end_stamp_ns = f.end_stamp_ns;
  d.T_world_sensor = Eigen::Isometry3d::Identity();
  std::lock_guard<std::mutex> lock(mu_);
  target->marks = kAll | kData;
  ++counts_.written;
  return slot;
}

// A free slot (one that exists first, so memory stays at the working-set size), or a new one
// while fewer than max_slots_ exist; marked All. nullptr when every slot is taken.
FrameCache::Slot* FrameCache::claim_locked(int& slot) {
  Slot* target = nullptr;
  for (size_t i = 0; i < slots_.size() && !target; ++i)
    if (!slots_[i].marks && !slots_[i].pins) slot = int(i), target = &slots_[i];
  if (!target && slots_.size() < max_slots_) {
    if (slots_.size() == slots_.capacity())  // doubling, but never past max_slots_ records
      slots_.reserve(std::min(max_slots_, std::max<size_t>(8, 2 * slots_.size())));
    slots_.emplace_back();
    slot = int(slots_.size() - 1);
    target = &slots_.back();
    target->data = std::make_unique<SlotData>();
    allocated_ += slot_bytes_;
  }
  if (target) target->marks = kAll;  // claimed: no reader touches it until Data is set
  return target;
}

void FrameCache::set_pose(int slot, const Eigen::Isometry3d& T_world_sensor) {
  if (!T_world_sensor.matrix().allFinite()) throw Error("frame cache: the pose is not finite");
  std::lock_guard<std::mutex> lock(mu_);
  check_slot(slot);
  Slot& s = slots_[slot];
  if (!(s.marks & kData))
    throw Error("frame cache: slot " + std::to_string(slot) + " holds no frame");
  if (s.marks & kBase) throw Error("frame cache: a base frame's pose is fixed");
  s.data->T_world_sensor = T_world_sensor;
}

int FrameCache::mark_base(int slot) {
  std::lock_guard<std::mutex> lock(mu_);
  check_slot(slot);
  Slot& s = slots_[slot];
  if (!(s.marks & kData))
    throw Error("frame cache: slot " + std::to_string(slot) + " holds no frame");
  if (s.marks & kBase) return -1;
  const SlotData& d = *s.data;
  s.marks |= kBase;
  ++base_generation_;
  int n = 0, drop = -1;
  double drop_dist = -1;
  int64_t drop_index = 0;
  const Eigen::Vector3d here = d.T_world_sensor.translation();
  for (size_t i = 0; i < slots_.size(); ++i) {
    if (!(slots_[i].marks & kBase)) continue;
    ++n;
    if (int(i) == slot) continue;
    const SlotData& o = *slots_[i].data;
    const double dist = (o.T_world_sensor.translation() - here).norm();
    if (dist > drop_dist || (dist == drop_dist && o.frame_index < drop_index))
      drop = int(i), drop_dist = dist, drop_index = o.frame_index;
  }
  if (n <= cfg_.max_bases) return -1;
  ++counts_.bases_dropped;
  free_locked(drop);
  return drop;
}

void FrameCache::replace_points(int slot, const float* xyz_m,
                                const Eigen::Isometry3d* T_world_sensor) {
  if (T_world_sensor && !T_world_sensor->matrix().allFinite())
    throw Error("frame cache: the pose is not finite");
  bool base = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    check_slot(slot);
    const Slot& s = slots_[slot];
    if (!(s.marks & kData))
      throw Error("frame cache: slot " + std::to_string(slot) + " holds no frame");
    if (s.pins > 0) throw Error("frame cache: slot " + std::to_string(slot) + " is being read");
    base = (s.marks & kBase) != 0;
    slots_[slot].marks &= static_cast<uint8_t>(~kData);  // not readable while it changes
  }
  SlotData& d = *slots_[slot].data;
  std::copy(xyz_m, xyz_m + d.xyz_m.size(), d.xyz_m.begin());
  if (T_world_sensor) d.T_world_sensor = *T_world_sensor;
  std::lock_guard<std::mutex> lock(mu_);
  slots_[slot].marks |= kData;
  if (base) ++base_generation_;
}

void FrameCache::clear(int slot) {
  std::lock_guard<std::mutex> lock(mu_);
  check_slot(slot);
  free_locked(slot);
}

void FrameCache::free_locked(int slot) {
  Slot& s = slots_[slot];
  if (!s.marks) return;
  if (s.marks & kBase) ++base_generation_;
  ++counts_.cleared;
  if (s.pins > 0) {
    s.marks &= static_cast<uint8_t>(~kBase);  // no longer offered as a base
    s.free_when_unpinned = true;
    return;
  }
  s.marks = 0;
}

FrameCache::Pin FrameCache::pin(int slot) const {
  std::lock_guard<std::mutex> lock(mu_);
  check_slot(slot);
  Slot& s = slots_[slot];
  if (!(s.marks & kData) || s.free_when_unpinned)
    throw Error("frame cache: slot " + std::to_string(slot) + " holds no frame");
  ++s.pins;
  return Pin(this, slot, s.data.get());
}

std::vector<FrameCache::Pin> FrameCache::pin_bases() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<int> idx;
  for (size_t i = 0; i < slots_.size(); ++i)
    if (slots_[i].marks & kBase) idx.push_back(int(i));
  std::sort(idx.begin(), idx.end(), [this](int a, int b) {
    return slots_[a].data->frame_index < slots_[b].data->frame_index;
  });
  std::vector<Pin> pins;
  for (int i : idx) {
    ++slots_[i].pins;
    pins.push_back(Pin(this, i, slots_[i].data.get()));
  }
  return pins;
}

void FrameCache::unpin(int slot) const {
  std::lock_guard<std::mutex> lock(mu_);
  Slot& s = slots_[slot];
  if (--s.pins == 0 && s.free_when_unpinned) {
    s.free_when_unpinned = false;
    s.marks = 0;
  }
}

FrameCache::Pin& FrameCache::Pin::operator=(Pin&& o) noexcept {
  if (this != &o) {
    reset();
    cache_ = o.cache_;
    slot_ = o.slot_;
    data_ = o.data_;
    o.cache_ = nullptr;
  }
  return *this;
}

void FrameCache::Pin::reset() {
  if (cache_) cache_->unpin(slot_);
  cache_ = nullptr;
}

const SlotData& FrameCache::Pin::data() const {
  if (!cache_) throw Error("frame cache: empty pin");
  return *data_;
}

uint8_t FrameCache::marks(int slot) const {
  std::lock_guard<std::mutex> lock(mu_);
  check_slot(slot);
  return slots_[slot].marks;
}

uint64_t FrameCache::base_generation() const {
  std::lock_guard<std::mutex> lock(mu_);
  return base_generation_;
}

CacheStats FrameCache::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  CacheStats s = counts_;
  s.slots_created = slots_.size();
  s.table_bytes = slots_.capacity() * sizeof(Slot);
  s.allocated_bytes = allocated_;
  for (const Slot& sl : slots_) {
    s.occupied += sl.marks != 0;
    s.bases += (sl.marks & kBase) != 0;
  }
  return s;
}

}  // namespace lidarnn::cache
