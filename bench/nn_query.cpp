// One NN workload in C++ alone, for profiling an engine (`perf record build/dev/nn_query ...`):
// frames 0-4 of a capture are the bases, frame 5 the query, each at its pose from a TUM file
// (the simulator writes one: `lidarnn simulate --tum`). Prints build and query medians, the
// same queries again with the first answers as hints (an ICP iteration), and the mismatches
// against brute force. The figures that compare with peers come from `lidarnn bench nn`.
//
//   nn_query CAPTURE POSES.tum [engine=exact] [reps=7] [stride=1]
//
// stride > 1 queries every stride-th valid point only: sparse queries, as the odometry's
// subsampled frame (1 m voxels keep about one point in ten of a 28,800-point frame).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/nn/engine.hpp"
#include "lidarnn/reader/reader.hpp"

#include "timing.hpp"

namespace {
using lidarnn_bench::Clock;
using lidarnn_bench::median;
using lidarnn_bench::ms;
std::vector<Eigen::Isometry3d> read_tum(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw lidarnn::Error("cannot open " + path);
  std::vector<Eigen::Isometry3d> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream s(line);
    double t, x, y, z, qx, qy, qz, qw;
    if (!(s >> t >> x >> y >> z >> qx >> qy >> qz >> qw))
      throw lidarnn::Error("bad TUM line: " + line);
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::Quaterniond(qw, qx, qy, qz).normalized().toRotationMatrix();
    T.translation() = Eigen::Vector3d(x, y, z);
    out.push_back(T);
  }
  return out;
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::string names;
    for (const std::string& e : lidarnn::nn::engine_names())
      names += (names.empty() ? "" : " | ") + e;
    std::fprintf(stderr, "usage: %s CAPTURE POSES.tum [engine: %s] [reps] [stride]\n", argv[0],
                 names.c_str());
    return 2;
  }
  try {
    const std::string method = argc > 3 ? argv[3] : lidarnn::nn::engine_names().front();
    const int reps = argc > 4 ? std::max(1, std::atoi(argv[4])) : 7;
    const size_t stride = argc > 5 ? static_cast<size_t>(std::max(1, std::atoi(argv[5]))) : 1;
    const auto poses = read_tum(argv[2]);
    auto reader = lidarnn::open_reader(argv[1], lidarnn::ReaderOptions{});
    std::vector<lidarnn::Frame> frames;
    while (auto f = reader->next())
      if (f->complete && f->index < static_cast<int64_t>(poses.size()))
        frames.push_back(std::move(*f));
    if (frames.size() < 6) throw lidarnn::Error("need 6 complete frames with poses");
    std::vector<lidarnn::nn::BaseFrameView> views;
    for (int b = 0; b < 5; ++b) {
      const auto& f = frames[b];
      views.push_back(
          {f.rings, f.columns, f.first.xyz_m.data(), f.first.valid.data(), poses[f.index], 0});
    }
    const auto& qf = frames[5];
    std::vector<double> q;
    size_t seen = 0;
    for (size_t c = 0; c < qf.cells(); ++c) {
      if (!qf.first.valid[c] || seen++ % stride != 0) continue;
      const float* p = qf.first.xyz_m.data() + 3 * c;
      const Eigen::Vector3d w = poses[qf.index] * Eigen::Vector3d(p[0], p[1], p[2]);
      q.insert(q.end(), {w.x(), w.y(), w.z()});
    }
    const size_t n = q.size() / 3;
    lidarnn::nn::QueryOptions opt;
    std::vector<double> build, query, hinted;
    lidarnn::nn::QueryResult res, res2;
    std::vector<int32_t> hb, hi;
    for (int r = 0; r < reps; ++r) {
      const auto t0 = Clock::now();
      lidarnn::nn::Engine engine(method, views);
      const auto t1 = Clock::now();
      opt.hint_base = opt.hint_index = nullptr;
      engine.query(q.data(), n, opt, res);
      const auto t2 = Clock::now();
      hb = res.base;
      hi = res.index;
      opt.hint_base = hb.data();
      opt.hint_index = hi.data();
      engine.query(q.data(), n, opt, res2);
      const auto t3 = Clock::now();
      build.push_back(ms(t0, t1));
      query.push_back(ms(t1, t2));
      hinted.push_back(ms(t2, t3));
    }
    lidarnn::nn::Engine oracle("brute", views);
    lidarnn::nn::QueryResult ref;
    opt.hint_base = opt.hint_index = nullptr;
    oracle.query(q.data(), n, opt, ref);
    size_t bad = 0;
    double comps = 0;
    for (size_t i = 0; i < n; ++i) {
      bad += res.sq_dist_m2[i] != ref.sq_dist_m2[i] || res2.sq_dist_m2[i] != ref.sq_dist_m2[i];
      comps += double(res.computations[i]);
    }
    std::printf(
        "{\"engine\": \"%s\", \"queries\": %zu, \"base_points\": %zu, \"build_ms\": %.3f, "
        "\"build_min_ms\": %.3f, \"query_ms\": %.3f, \"query_min_ms\": %.3f, "
        "\"hinted_query_ms\": %.3f, \"ns_per_query\": %.1f, \"computations_per_query\": %.1f, "
        "\"mismatches\": %zu}\n",
        method.c_str(), n, oracle.bases().points(), median(build),
        *std::min_element(build.begin(), build.end()), median(query),
        *std::min_element(query.begin(), query.end()), median(hinted),
        median(query) * 1e6 / double(n), comps / double(n), bad);
    return bad == 0 ? 0 : 1;
  } catch (const lidarnn::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
