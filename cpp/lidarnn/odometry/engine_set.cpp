#include "lidarnn/odometry/engine_set.hpp"

#include <algorithm>
#include <utility>

#include "lidarnn/odometry/preprocess.hpp"

namespace lidarnn::odometry {

std::unique_ptr<nn::Engine> EngineSet::make_engine(const std::vector<nn::BaseFrameView>& views,
                                                   const nn::Engine* reuse) const {
  return std::make_unique<nn::Engine>(opt_.engine, views, opt_.build, reuse);
}

void EngineSet::search(const double* q_world, size_t n, const nn::QueryOptions& opt,
                       nn::QueryResult& out) {
  if (combined_)
    combined_->query(q_world, n, opt, out);
  else
    nn::query_merged(engine_ptrs_, q_world, n, opt, out, part_);
}

EngineSet::Prepared EngineSet::thin(const cache::FrameCache& cache, int slot,
                                    const cache::SlotData& d) const {
  Prepared p;
  p.slot = slot;
  p.frame_index = d.frame_index;
  std::vector<uint32_t> thinned =
      voxel_thin_cells(d.xyz_m.data(), d.valid.data(), d.valid.size(), opt_.base_voxel_m);
  // only the thinned cells are ever matched: only they need normals
  p.normal_sensor.resize(d.xyz_m.size());
  organized_normals(d.xyz_m.data(), d.valid.data(), cache.rings(), cache.columns(),
                    p.normal_sensor.data(), 1.0, thinned.data(), thinned.size(), opt_.threads);
  p.voxels = base_voxels(d.xyz_m.data(), std::move(thinned), d.T_world_sensor, opt_.base_voxel_m);
  return p;
}

void EngineSet::prepare(const cache::FrameCache& cache, int slot) {
  const cache::FrameCache::Pin pin = cache.pin(slot);
  prepared_.push_back(thin(cache, slot, pin.data()));
}

void EngineSet::forget(int slot) {
  bases_.erase(std::remove_if(bases_.begin(), bases_.end(),
                              [slot](const Base& b) { return b.slot == slot; }),
               bases_.end());
  prepared_.erase(std::remove_if(prepared_.begin(), prepared_.end(),
                                 [slot](const Prepared& p) { return p.slot == slot; }),
                  prepared_.end());
}

bool EngineSet::sync(const cache::FrameCache& cache) {
  if (cache.base_generation() == generation_) return false;
  generation_ = cache.base_generation();
  rebuild(cache);
  return true;
}

EngineSet::Base EngineSet::make_base(const cache::FrameCache& cache,
                                     const cache::FrameCache::Pin& pin) {
  const cache::SlotData& d = pin.data();
  Base b;
  b.slot = pin.slot();
  b.frame_index = d.frame_index;
  b.key = next_key_++;
  // the cells prepared when it was marked, else (points replaced since) anew
  auto it = std::find_if(prepared_.begin(), prepared_.end(), [&](const Prepared& p) {
    return p.slot == pin.slot() && p.frame_index == d.frame_index;
  });
  Prepared p = it != prepared_.end() ? std::move(*it) : thin(cache, pin.slot(), d);
  b.voxels = std::move(p.voxels);
  b.normal_sensor = std::move(p.normal_sensor);
  return b;
}

void EngineSet::thin_together(size_t cells) {
  // a base's searched cells depend on the bases before it (with opt_.thin_together): found
  // again when those changed, all at once, each test needing every earlier base's voxels
  std::vector<uint64_t> claims;
  bool changed = false;
  for (Base& b : bases_) {
    if (!opt_.thin_together) claims.clear();
    if (b.searched_key == 0 || b.claims != claims) {
      changed = true;
      b.claims = claims;
      b.searched_key = next_key_++;
    }
    claims.push_back(b.key);
  }
  if (!changed) return;
  std::vector<const BaseVoxels*> voxels;
  std::vector<uint8_t*> searched;
  for (Base& b : bases_) {
    b.searched.resize(cells);
    if (!opt_.thin_together) {  // each base alone: its own thinning
      odometry::thin_together({&b.voxels}, {b.searched.data()}, cells);
      continue;
    }
    voxels.push_back(&b.voxels);
    searched.push_back(b.searched.data());
  }
  if (opt_.thin_together) odometry::thin_together(voxels, searched, cells);
}

void EngineSet::rebuild(const cache::FrameCache& cache) {
  const std::vector<cache::FrameCache::Pin> pins = cache.pin_bases();
  std::vector<Base> next;
  for (const auto& pin : pins) {
    auto it = std::find_if(bases_.begin(), bases_.end(), [&](const Base& b) {
      return b.slot == pin.slot() && b.frame_index == pin.data().frame_index;
    });
    next.push_back(it != bases_.end() ? std::move(*it) : make_base(cache, pin));
  }
  bases_ = std::move(next);
  thin_together(size_t(cache.rings()) * size_t(cache.columns()));
  if (!opt_.combined) {
    for (size_t b = 0; b < bases_.size(); ++b) {
      Base& e = bases_[b];
      const cache::SlotData& d = pins[b].data();
      if (!e.engine || e.engine_key != e.searched_key) {
        e.engine = make_engine({{cache.rings(), cache.columns(), d.xyz_m.data(), e.searched.data(),
                                 d.T_world_sensor, e.searched_key}});
        e.engine_key = e.searched_key;
      }
    }
  }
  prepared_.clear();  // taken above, or of frames no longer bases
  targets_.clear();
  engine_ptrs_.clear();
  if (opt_.combined) {
    // one engine over every base, rebuilt when they change; what it prepared for the bases it
    // keeps (world points, leaves) is reused by key
    std::vector<nn::BaseFrameView> views;
    for (size_t b = 0; b < pins.size(); ++b) {
      const cache::SlotData& d = pins[b].data();
      views.push_back({cache.rings(), cache.columns(), d.xyz_m.data(), bases_[b].searched.data(),
                       d.T_world_sensor, bases_[b].searched_key});
    }
    combined_ = make_engine(views, combined_.get());
  }
  for (size_t b = 0; b < bases_.size(); ++b) {
    const Base& e = bases_[b];
    if (e.engine) engine_ptrs_.push_back(e.engine.get());
    // the engine's own copy of the frame (the pins go at the end of this function)
    const nn::Base& base = e.engine ? e.engine->bases().base(0) : combined_->bases().base(b);
    targets_.push_back({base.xyz_m.data(), base.T_world_base, nullptr, e.normal_sensor.data()});
  }
}

}  // namespace lidarnn::odometry
