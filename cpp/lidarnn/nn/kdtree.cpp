#include "lidarnn/nn/kdtree.hpp"

#include <nanoflann.hpp>

#include <chrono>
#include <cmath>

#include "lidarnn/nn/brute_force.hpp"

namespace lidarnn::nn {

namespace {

struct Cloud {  // nanoflann's dataset adaptor over the BaseSet's SoA arrays
  const BaseSet* set;
  size_t kdtree_get_point_count() const { return set->points(); }
  double kdtree_get_pt(size_t i, size_t dim) const {
    return dim == 0 ? set->wx()[i] : dim == 1 ? set->wy()[i] : set->wz()[i];
  }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};

thread_local int64_t t_evaluations = 0;  // distance computations of the current query

// nanoflann's L2_Simple_Adaptor plus a counter, so the statistics count the tree's real work.
struct CountingL2 {
  using ElementType = double;
  using DistanceType = double;
  const Cloud& data;
  explicit CountingL2(const Cloud& d) : data(d) {}
  double evalMetric(const double* a, size_t b_idx, size_t size) const {
    ++t_evaluations;
    double r = 0;
    for (size_t i = 0; i < size; ++i) {
      const double diff = a[i] - data.kdtree_get_pt(b_idx, i);
      r += diff * diff;
    }
    return r;
  }
  double accum_dist(double a, double b, size_t) const { return (a - b) * (a - b); }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<CountingL2, Cloud, 3, uint32_t>;

}  // namespace

struct KdTree::Impl {
  Cloud cloud;
  Tree tree;
  Impl(const BaseSet& s, int leaf)
      : cloud{&s},
        tree(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(static_cast<size_t>(leaf))) {}
};

KdTree::KdTree(const BaseSet& bases, int leaf_size) : set_(bases) {
  const auto t0 = std::chrono::steady_clock::now();
  impl_ = std::make_unique<Impl>(bases, leaf_size);
  if (bases.points() > 0) impl_->tree.buildIndex();
  build_ms_ =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

KdTree::~KdTree() = default;

void KdTree::query(const double* q, size_t n, const QueryOptions& opt, QueryResult& out) const {
  check_options(opt);
  out.reset(n, opt.k);
  const size_t m = set_.points();
  if (m == 0) return;
  const double limit = cutoff_m2(opt);
  // a few extra neighbours so exact distance ties at the k-th place resolve to the lowest index
  const size_t want = std::min(m, static_cast<size_t>(opt.k) + 4);
  parallel_for(n, opt.threads, [&](size_t begin, size_t end) {
    std::vector<uint32_t> idx(want);
    std::vector<double> dist(want);
    for (size_t i = begin; i < end; ++i) {
      const double* p = q + 3 * i;
      if (!finite3(p)) continue;
      t_evaluations = 0;
      nanoflann::KNNResultSet<double, uint32_t> rs(want);
      rs.init(idx.data(), dist.data());
      impl_->tree.findNeighbors(rs, p, nanoflann::SearchParams(32, 0.0f, true));
      KBest best;
      best.init(opt.k, limit);
      const auto offer = [&](uint32_t id) {
        best.offer(sq_dist_m2(p[0], p[1], p[2], set_.wx()[id], set_.wy()[id], set_.wz()[id]),
                   set_.base_of()[id], set_.cell_of()[id]);
      };
      const size_t got = rs.size();
      if (got == want && want > size_t(opt.k) && !(dist[want - 1] > dist[opt.k - 1])) {
        // the tie at the k-th place may go on beyond the extra neighbours (duplicate points):
        // every point within that distance, so the lowest (base, index) wins as the rule says
        std::vector<std::pair<uint32_t, double>> all;
        impl_->tree.radiusSearch(p, std::nextafter(dist[opt.k - 1], kInf), all,
                                 nanoflann::SearchParams(32, 0.0f, false));
        for (const auto& [id, d] : all) offer(id);
      } else {
        for (size_t j = 0; j < got; ++j) offer(idx[j]);
      }
      best.store(out, i);
      out.computations[i] = t_evaluations;
    }
  });
}

}  // namespace lidarnn::nn
