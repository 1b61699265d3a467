// Objects shared by threads (issue 20, item 1): one engine answers concurrent queries with the
// answers of one thread (the engines are read-only while they answer), and the bindings' guard
// refuses a second concurrent caller of an object with state. Run under ThreadSanitizer by
// `make tsan`.
#include <gtest/gtest.h>

#include <atomic>
#include <thread>
#include <vector>

#include "bindings/concurrency.hpp"
#include "lidarnn/error.hpp"
#include "lidarnn/nn/engine.hpp"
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

}  // namespace
