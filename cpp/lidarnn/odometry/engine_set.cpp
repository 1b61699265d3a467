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
  p.cells = voxel_thin(d.xyz_m.data(), d.valid.data(), d.valid.size(), opt_.base_voxel_m);
  // only the searched cells are ever matched: only they need normals
  p.normal_sensor.resize(d.xyz_m.size());
  organized_normals(d.xyz_m.data(), d.valid.data(), cache.rings(), cache.columns(),
                    p.normal_sensor.data(), 1.0, p.cells.data(), opt_.threads);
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
  b.searched = std::move(p.cells);
  b.normal_sensor = std::move(p.normal_sensor);
  if (!opt_.combined)
    b.engine = make_engine({{cache.rings(), cache.columns(), d.xyz_m.data(), b.searched.data(),
                             d.T_world_sensor, b.key}});
  return b;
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
                       d.T_world_sensor, bases_[b].key});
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
