// Objects shared by threads (issue 20, item 1): one engine answers concurrent queries with the
// answers of one thread (the engines are read-only while they answer), and the bindings' guard
// refuses a second concurrent caller of an object with state. Run under ThreadSanitizer by
// `make tsan`.
#include <gtest/gtest.h>

#include <atomic>
#include <stdexcept>
#include <thread>
#include <vector>

#include "bindings/concurrency.hpp"
#include "lidarnn/error.hpp"
#include "lidarnn/nn/engine.hpp"
#include "lidarnn/nn/parallel.hpp"
#include "scan_util.hpp"

namespace {

using namespace lidarnn;

std::vector<double> world_points(const Frame& f, const Eigen::Isometry3d& T) {
  std::vector<double> q;
  for (size_t c = 0; c < f.cells(); ++c) {
    if (!f.first.valid[c]) continue;
    const Eigen::Vector3d p = T * Eigen::Vector3d(f.first.xyz_m[3 * c], f.first.xyz_m[3 * c + 1],
                                                  f.first.xyz_m[3 * c + 2]);
    q.insert(q.end(), {p.x(), p.y(), p.z()});
  }
  return q;
}

TEST(Threads, OneEngineAnswersConcurrentQueriesAsOneThreadDoes) {
  const sim::Scene scene = sim::Scene::make("street", 2);
  const Eigen::Isometry3d T0 = lidarnn_test::pose_xyz_yaw(0, 0, 1.8, 0);
  const Eigen::Isometry3d T1 = lidarnn_test::pose_xyz_yaw(0.7, 0.1, 1.8, 2.0);
  const Frame b0 = lidarnn_test::organized_scan(scene, T0, 900, 1'000'000'000, 0);
  const Frame q0 = lidarnn_test::organized_scan(scene, T1, 900, 1'100'000'000, 1);
  const std::vector<double> q = world_points(q0, T1);
  const size_t n = q.size() / 3;
  for (const std::string& method : nn::engine_names()) {
    nn::BaseFrameView v;
    v.rings = b0.rings;
    v.columns = b0.columns;
    v.xyz_m = b0.first.xyz_m.data();
    v.valid = b0.first.valid.data();
    v.T_world_base = T0;
    const nn::Engine engine(method, {v}, nn::BuildOptions{0.2, 50});
    nn::QueryOptions one, eight;
    eight.k = 8;
    nn::QueryResult ref1, ref8;
    engine.query(q.data(), n, one, ref1);
    engine.query(q.data(), 64, eight, ref8);
    std::atomic<int> mismatches{0};
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t) {
      threads.emplace_back([&, t] {
        nn::QueryResult r;
        for (int rep = 0; rep < 3; ++rep) {
          const bool wide = (t + rep) % 2 == 0;
          engine.query(q.data(), wide ? n : 64, wide ? one : eight, r);
          const nn::QueryResult& ref = wide ? ref1 : ref8;
          if (r.sq_dist_m2 != ref.sq_dist_m2 || r.index != ref.index || r.base != ref.base)
            ++mismatches;
        }
      });
    }
    for (auto& th : threads) th.join();
    EXPECT_EQ(mismatches.load(), 0) << method;
  }
}

TEST(Threads, QueryOptionsOutOfRangeAreErrors) {
  nn::QueryOptions o;
  o.k = 65;
  EXPECT_THROW(nn::check_query_options(o), Error);
  o.k = 1;
  o.threads = 0;
  EXPECT_THROW(nn::check_query_options(o), Error);
  o.threads = 1;
  o.max_distance_m = std::nan("");
  EXPECT_THROW(nn::check_query_options(o), Error);
  o.max_distance_m = nn::kInf;
  EXPECT_NO_THROW(nn::check_query_options(o));
}

TEST(Threads, ExclusiveUseRefusesASecondCallerAndFreesOnExit) {
  lidarnn_py::ExclusiveUse use;
  std::atomic<bool> inside{false}, release{false};
  std::thread holder([&] {
    lidarnn_py::ExclusiveUse::Lease lease(use, "Thing.call");
    inside = true;
    while (!release) std::this_thread::yield();
  });
  while (!inside) std::this_thread::yield();
  EXPECT_THROW(lidarnn_py::ExclusiveUse::Lease(use, "Thing.call"), Error);
  release = true;
  holder.join();
  EXPECT_NO_THROW(lidarnn_py::ExclusiveUse::Lease(use, "Thing.call"));
  try {  // freed by the exception path too
    lidarnn_py::ExclusiveUse::Lease lease(use, "Thing.call");
    throw std::runtime_error("inside");
  } catch (const std::runtime_error&) {
  }
  EXPECT_NO_THROW(lidarnn_py::ExclusiveUse::Lease(use, "Thing.call"));
}

TEST(ParallelFor, EveryIndexOnceForAnySplit) {
  for (const size_t n : {0, 1, 3, 17, 1000, 4099})
    for (const int threads : {1, 2, 3, 8}) {
      std::vector<std::atomic<int>> seen(n);
      nn::parallel_for(n, threads, [&](size_t begin, size_t end) {
        ASSERT_LE(begin, end);
        ASSERT_LE(end, n);
        for (size_t i = begin; i < end; ++i) ++seen[i];
      });
      for (size_t i = 0; i < n; ++i)
        ASSERT_EQ(seen[i].load(), 1) << n << " " << threads << " " << i;
    }
}

TEST(ParallelFor, ABlockThatThrowsIsRethrownAfterTheOthersFinish) {
  std::atomic<size_t> done{0};
  EXPECT_THROW(nn::parallel_for(1000, 2,
                                [&](size_t begin, size_t end) {
                                  if (begin == 0) throw std::runtime_error("block 0");
                                  done += end - begin;
                                }),
               std::runtime_error);
  EXPECT_GT(done.load(), 0u);  // the other blocks ran and returned before the call did
  // the pool still serves the next call
  std::atomic<size_t> sum{0};
  nn::parallel_for(100, 2, [&](size_t begin, size_t end) { sum += end - begin; });
  EXPECT_EQ(sum.load(), 100u);
}

TEST(ParallelFor, CallersInSeveralThreadsShareThePool) {
  std::vector<std::thread> callers;
  std::atomic<size_t> wrong{0};
  for (int c = 0; c < 4; ++c)
    callers.emplace_back([&, c] {
      for (int rep = 0; rep < 200; ++rep) {
        const size_t n = 64 + 37 * static_cast<size_t>(c) + static_cast<size_t>(rep);
        std::vector<int> hits(n, 0);  // each index written by one block only
        nn::parallel_for(n, 2 + c % 2, [&](size_t begin, size_t end) {
          for (size_t i = begin; i < end; ++i) ++hits[i];
        });
        for (const int h : hits) wrong += h != 1;
      }
    });
  for (auto& t : callers) t.join();
  EXPECT_EQ(wrong.load(), 0u);
}

TEST(ParallelFor, ATaskRunsOnceWhoeverRunsItAndRethrowsOnWait) {
  for (int rep = 0; rep < 100; ++rep) {
    std::atomic<int> runs{0};
    nn::Task t([&] { ++runs; });
    if (rep % 2) std::this_thread::yield();  // a helper may take it first, or wait() runs it
    t.wait();
    EXPECT_EQ(runs.load(), 1);
    EXPECT_FALSE(t.pending());
    t.wait();  // nothing left to wait for
  }
  nn::Task bad([] { throw std::runtime_error("task"); });
  EXPECT_THROW(bad.wait(), std::runtime_error);
  std::atomic<int> runs{0};
  {
    nn::Task dropped([&] { ++runs; });
    nn::Task replaced([&] { ++runs; });
    replaced = nn::Task([&] { ++runs; });  // the one replaced has run first
  }                                        // destroyed: waited for
  EXPECT_EQ(runs.load(), 3);
}

}  // namespace
