// The odometry loop in C++ alone (no Python around it): per-stage medians for one capture, for
// profiling the core (`perf record build/dev/odometry_stages drive.pcap`). The figures that
// compare with peers come from bench/odometry.py.
//
//   odometry_stages CAPTURE [engine=exact] [combined=1] [voxel_m=1.0] [base_voxel_m=0.2] [reps=1]
//                   [coarse_stride=1] [first_prediction_trial=1]
//
// ODOMETRY_STAGES_PER_FRAME=1 also prints each frame's times, iterations, queries and distance
// computations (stderr; the computations do not depend on the machine's load).
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/odometry/odometry.hpp"
#include "lidarnn/reader/reader.hpp"

#include "timing.hpp"

namespace {
double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / double(v.size());
}
using lidarnn_bench::median;
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr,
                 "usage: %s CAPTURE [engine] [combined 0|1] [voxel_m] [base_voxel_m] [reps] "
                 "[coarse_stride] [first_prediction_trial]\n",
                 argv[0]);
    return 2;
  }
  try {
    lidarnn::odometry::OdometryConfig cfg;
    if (argc > 2) cfg.engine = argv[2];
    if (argc > 3) cfg.combined_engine = std::atoi(argv[3]) != 0;
    if (argc > 4) cfg.voxel_m = std::atof(argv[4]);
    if (argc > 5) cfg.base_voxel_m = std::atof(argv[5]);
    if (argc > 7) cfg.coarse_stride = std::atoi(argv[7]);
    if (argc > 8) cfg.first_prediction_trial = std::atoi(argv[8]) != 0;
    auto reader = lidarnn::open_reader(argv[1], lidarnn::ReaderOptions{});
    std::vector<lidarnn::Frame> frames;
    while (auto f = reader->next())
      if (f->complete) frames.push_back(std::move(*f));
    // reps > 1: the whole sequence again with a fresh odometry (the same poses), each stage
    // of each frame timed at its least over the reps: a shared machine's bursts filtered out
    const int reps = argc > 6 ? std::max(1, std::atoi(argv[6])) : 1;
    const size_t nf = frames.size() > 0 ? frames.size() - 1 : 0;
    std::vector<double> search(nf, 1e300), build(nf, 1e300), solve(nf, 1e300), other(nf, 1e300),
        total(nf, 1e300), match(nf, 1e300), deskew(nf, 1e300), cache(nf, 1e300),
        subsample(nf, 1e300), queries(nf), iterations(nf), comps(nf), comps_total(nf);
    int bases = 0, flagged = 0;
    for (int rep = 0; rep < reps; ++rep) {
      lidarnn::odometry::Odometry odo(cfg);
      bases = flagged = 0;
      for (size_t i = 0; i < frames.size(); ++i) {
        const auto r = odo.register_frame(frames[i]);
        if (i == 0) continue;  // the first frame only defines the world
        const size_t k = i - 1;
        const double rest = r.deskew_ms + r.cache_ms + r.subsample_ms + r.transform_ms;
        search[k] = std::min(search[k], r.search_ms);
        build[k] = std::min(build[k], r.build_ms);
        solve[k] = std::min(solve[k], r.solve_ms);
        other[k] = std::min(other[k], rest);
        deskew[k] = std::min(deskew[k], r.deskew_ms);
        cache[k] = std::min(cache[k], r.cache_ms);
        subsample[k] = std::min(subsample[k], r.subsample_ms);
        total[k] = std::min(total[k], r.search_ms + r.build_ms + r.solve_ms + rest);
        // the 5 ms goal counts search + matching (build, transform, search, solve), as
        // bench/odometry.py
        match[k] = std::min(match[k], r.build_ms + r.transform_ms + r.search_ms + r.solve_ms);
        queries[k] = double(r.queries);
        iterations[k] = r.iterations;
        comps[k] = double(r.computations) / std::max<double>(1, double(r.queries) * r.iterations);
        comps_total[k] = double(r.computations);
        bases += r.base;
        flagged += !r.ok;
      }
    }
    if (std::getenv("ODOMETRY_STAGES_PER_FRAME") != nullptr)
      for (size_t k = 0; k < nf; ++k)
        std::fprintf(stderr,
                     "frame %zu: match %.3f ms (build %.3f search %.3f solve %.3f) iterations %.0f "
                     "queries %.0f computations %.0f\n",
                     k + 1, match[k], build[k], search[k], solve[k], iterations[k], queries[k],
                     comps_total[k]);
    std::printf(
        "{\"frames\": %zu, \"bases\": %d, \"flagged\": %d, \"queries\": %.0f, \"iterations\": "
        "%.0f, \"computations_per_query\": %.1f, "
        "\"search_ms\": %.3f, \"build_ms\": %.3f, \"solve_ms\": %.3f, \"other_ms\": %.3f (deskew "
        "%.3f, cache %.3f, subsample %.3f), "
        "\"total_ms\": %.3f, \"search_match_ms\": {\"median\": %.3f, \"mean\": %.3f, \"max\": "
        "%.3f}}\n",
        frames.size(), bases, flagged, median(queries), median(iterations), median(comps),
        median(search), median(build), median(solve), median(other), median(deskew), median(cache),
        median(subsample), median(total), median(match), mean(match),
        match.empty() ? 0.0 : *std::max_element(match.begin(), match.end()));
  } catch (const lidarnn::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
