// BruteForce, the oracle, against the plainest float64 loop, on the ray-cast scenes of
// nn_scenes.hpp.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "lidarnn/nn/base_set.hpp"
#include "lidarnn/nn/brute_force.hpp"
#include "nn_scenes.hpp"

namespace {

using namespace lidarnn::nn;
using namespace nn_scenes;

// The oracle's float32 pass must not change a bit: BruteForce against the plainest float64 loop
// (every point offered to a KBest), on scans with ties (a frame twice), queries near and far,
// non-finite ones among them, a centre far from the origin, a spread too large for the float
// pass (float64 alone), one thread and three.
TEST(BruteForce, FloatPassEqualsPlainFloat64) {
  std::mt19937 rng(11);
  Sensor s;
  s.offsets = true;
  s.columns = 300;
  for (double offset_m : {0.0, 2.5e5, 4.0e7}) {
    const Frame f = scan(s, random_pose(rng, 3, false), rng);
    std::vector<Frame> frames = {f, scan(s, random_pose(rng, 3, true), rng), f};
    for (Frame& g : frames)
      g.T_world_sensor.translation() += Eigen::Vector3d(offset_m, 0.3 * offset_m, 0);
    if (offset_m > 1e7)
      frames[1].T_world_sensor.translation() = Eigen::Vector3d::Zero();  // spread > 1e7 m
    const BaseSet set(views(frames));
    std::vector<double> q;
    add_frame_queries(frames[0], Eigen::Isometry3d::Identity(), q);
    q = subsample(q, 7);
    for (size_t i = 0; i < set.points(); i += 53)
      q.insert(q.end(), {set.wx()[i], set.wy()[i], set.wz()[i]});
    add_special_queries(frames, 1.0, 10, rng, q);
    std::uniform_real_distribution<double> u(-1, 1);
    for (int i = 0; i < 50; ++i) {
      const Eigen::Vector3d p =
          frames[0].T_world_sensor.translation() + 3000.0 * Eigen::Vector3d(u(rng), u(rng), u(rng));
      q.insert(q.end(), {p.x(), p.y(), p.z()});
    }
    // non-finite queries in every chunk of the brute force's queries (64), at changing slots
    for (size_t i = 5; i < q.size() / 3; i += 37) q[3 * i + i % 3] = i % 2 ? NAN : -INFINITY;
    const size_t n = q.size() / 3;
    for (int k : {1, 5})
      for (double max_d : {kInf, 0.3})
        for (int threads : {1, 3}) {
          QueryOptions opt = options(k, max_d);
          opt.threads = threads;
          QueryResult want, got;
          want.reset(n, k);
          for (size_t i = 0; i < n; ++i) {
            if (!finite3(&q[3 * i])) continue;
            KBest best;
            best.init(k, max_d * max_d);
            for (size_t j = 0; j < set.points(); ++j)
              best.offer(sq_dist_m2(q[3 * i], q[3 * i + 1], q[3 * i + 2], set.wx()[j], set.wy()[j],
                                    set.wz()[j]),
                         set.base_of()[j], set.cell_of()[j]);
            best.store(want, i);
          }
          BruteForce(set).query(q.data(), n, opt, got);
          char what[80];
          std::snprintf(what, sizeof what, "brute offset %.0f k %d max %.1f threads %d", offset_m,
                        k, max_d, threads);
          expect_same(got, want, what);
        }
  }
}

}  // namespace
