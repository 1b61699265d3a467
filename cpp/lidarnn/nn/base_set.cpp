#include "lidarnn/nn/base_set.hpp"

#include <algorithm>
#include <cmath>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/cells.hpp"

namespace lidarnn::nn {

std::shared_ptr<const Base> BaseSet::find(uint64_t key) const {
  if (key == 0) return nullptr;
  for (const auto& b : bases_)
    if (b->key == key) return b;
  return nullptr;
}

void BaseSet::throw_not_flat() { throw Error("BaseSet: built without flat arrays (flat = false)"); }

BaseSet::BaseSet(const std::vector<BaseFrameView>& frames, const BaseSet* reuse, bool flat)
    : flat_(flat) {
  for (size_t bi = 0; bi < frames.size(); ++bi) {
    const BaseFrameView& f = frames[bi];
    if (f.rings <= 0 || f.columns <= 0 || !f.xyz_m)
      throw Error("base " + std::to_string(bi) + ": empty or unshaped frame");
    if (!f.T_world_base.matrix().allFinite())
      throw Error("base " + std::to_string(bi) + ": pose is not finite");
    if (auto old = reuse ? reuse->find(f.key) : nullptr) {
      if (old->rings != f.rings || old->columns != f.columns)
        throw Error("base " + std::to_string(bi) + ": key reused for another grid");
      points_ += old->cell.size();
      bases_.push_back(std::move(old));  // the same points at the same pose: shared
      continue;
    }
    auto b = std::make_shared<Base>();
    b->key = f.key;
    b->rings = f.rings;
    b->columns = f.columns;
    b->T_world_base = f.T_world_base;
    b->T_base_world = f.T_world_base.inverse();
    const size_t cells = static_cast<size_t>(f.rings) * f.columns;
    b->xyz_m.assign(f.xyz_m, f.xyz_m + 3 * cells);
    // the valid cells, then only those transformed (an odometry base keeps one cell in five:
    // transforming every cell was most of a new base's time)
    b->cell.resize(cells + kUsableSlack);
    // int32 storage written as uint32 (a cell index is below 2^31): the same object, allowed
    const size_t k =
        usable_cells(f.xyz_m, f.valid, cells, reinterpret_cast<uint32_t*>(b->cell.data()));
    b->cell.resize(k);
    b->valid.assign(cells, 0);
    for (size_t i = 0; i < k; ++i) b->valid[size_t(b->cell[i])] = 1;
    for (auto* v : {&b->wx, &b->wy, &b->wz}) v->resize(k);
    for (size_t i = 0; i < k; ++i) {
      const float* p = f.xyz_m + 3 * size_t(b->cell[i]);
      const Eigen::Vector3d w = f.T_world_base * Eigen::Vector3d(p[0], p[1], p[2]);
      b->wx[i] = w.x();
      b->wy[i] = w.y();
      b->wz[i] = w.z();
    }
    points_ += b->cell.size();
    bases_.push_back(std::move(b));
  }
  if (!flat_) return;
  for (auto* v : {&wx_, &wy_, &wz_}) v->reserve(points_);
  base_of_.reserve(points_);
  cell_of_.reserve(points_);
  for (size_t bi = 0; bi < bases_.size(); ++bi) {
    const Base& b = *bases_[bi];
    wx_.insert(wx_.end(), b.wx.begin(), b.wx.end());
    wy_.insert(wy_.end(), b.wy.begin(), b.wy.end());
    wz_.insert(wz_.end(), b.wz.begin(), b.wz.end());
    cell_of_.insert(cell_of_.end(), b.cell.begin(), b.cell.end());
    base_of_.insert(base_of_.end(), b.cell.size(), static_cast<int32_t>(bi));
  }
}

void check_query_options(const QueryOptions& opt) {
  auto bad = [](const std::string& what) { throw Error("query options: " + what); };
  if (opt.k < 1 || opt.k > kMaxNeighbours)
    bad("k must be in 1.." + std::to_string(kMaxNeighbours) + ", got " + std::to_string(opt.k));
  if (opt.threads < 1 || opt.threads > kMaxQueryThreads)
    bad("threads must be in 1.." + std::to_string(kMaxQueryThreads) + ", got " +
        std::to_string(opt.threads));
  if (!(opt.max_distance_m >= 0))  // NaN fails too
    bad("max_distance_m must be >= 0 (inf: no cut-off), got " + std::to_string(opt.max_distance_m));
}

void check_build_options(const BuildOptions& opt) {
  auto bad = [](const std::string& what) { throw Error("build options: " + what); };
  if (!(opt.nnt_m >= 0) || !std::isfinite(opt.nnt_m))
    bad("nnt_m must be finite and >= 0, got " + std::to_string(opt.nnt_m));
  if (opt.lookahead < 0) bad("lookahead must be >= 0, got " + std::to_string(opt.lookahead));
}

void QueryResult::reset(size_t n_queries, int k_neighbours) {
  n = n_queries;
  k = k_neighbours;
  const size_t m = n * static_cast<size_t>(k);
  sq_dist_m2.assign(m, kInf);
  base.assign(m, -1);
  index.assign(m, -1);
  found.assign(m, 0);
  computations.assign(n, 0);
}

void KBest::store(QueryResult& r, size_t q) const {
  const size_t o = q * static_cast<size_t>(r.k);
  for (int j = 0; j < n; ++j) {
    r.sq_dist_m2[o + j] = d[j];
    r.base[o + j] = b[j];
    r.index[o + j] = i[j];
    r.found[o + j] = 1;
  }
}

}  // namespace lidarnn::nn
