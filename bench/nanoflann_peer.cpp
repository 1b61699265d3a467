// nanoflann as its users call it, for `lidarnn bench nn`'s plain-nanoflann row: one float32
// cloud (the bases' world points, concatenated in base order), a
// KDTreeSingleIndexAdaptor<L2_Simple_Adaptor<float, Cloud>, Cloud, 3> built over it with
// KDTreeSingleIndexAdaptorParams(leaf), and knnSearch (k = 1) per query, one thread. No lidarnn
// code is involved, so the row measures the library, not lidarnn's wrapper around it.
//
//   nanoflann_peer BASES.f32 QUERIES.f32 OUT_DIR [leaves=10,16,20,32] [reps=5]
//
// BASES.f32 and QUERIES.f32: float32 x y z triplets, little-endian, nothing else. Per leaf size
// it prints one JSON line (build and query medians and minima, ms) and writes
// OUT_DIR/answers_leaf<L>.bin: the queries' indices into the cloud (uint32) and then their
// squared distances (float32), from the last repetition. The repetitions run the leaf sizes in
// turn, so a change of machine load reaches each of them alike.
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nanoflann.hpp>

#include "timing.hpp"

namespace {

using lidarnn_bench::Clock;
using lidarnn_bench::median;
using lidarnn_bench::ms;

// The point-cloud adaptor of nanoflann's examples (examples/utils.h), over packed x y z floats.
struct Cloud {
  std::vector<float> xyz;
  size_t kdtree_get_point_count() const { return xyz.size() / 3; }
  float kdtree_get_pt(size_t i, size_t d) const { return xyz[3 * i + d]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};

using Tree =
    nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, Cloud>, Cloud, 3>;

std::vector<float> read_points(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw std::runtime_error("cannot open " + path);
  const auto bytes = static_cast<size_t>(in.tellg());
  if (bytes == 0 || bytes % (3 * sizeof(float)) != 0)
    throw std::runtime_error(path + ": " + std::to_string(bytes) +
                             " bytes, not a whole number of float32 x y z points (12 bytes each)");
  std::vector<float> out(bytes / sizeof(float));
  in.seekg(0);
  if (!in.read(reinterpret_cast<char*>(out.data()), static_cast<std::streamsize>(bytes)))
    throw std::runtime_error("cannot read " + path);
  return out;
}

std::vector<size_t> parse_leaves(const std::string& list) {
  std::vector<size_t> out;
  std::stringstream s(list);
  std::string item;
  while (std::getline(s, item, ',')) {
    char* end = nullptr;
    const long leaf = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || leaf < 1)
      throw std::runtime_error("leaf sizes: '" + item + "' is not a positive integer");
    out.push_back(static_cast<size_t>(leaf));
  }
  if (out.empty()) throw std::runtime_error("leaf sizes: none given");
  return out;
}

struct Answers {
  std::vector<uint32_t> index;
  std::vector<float> sq_dist_m2;
};

struct Timings {
  std::vector<double> build_ms, query_ms;
};

// One repetition for one leaf size: build the tree, then answer every query in the given order.
void build_and_query(const Cloud& cloud, const std::vector<float>& queries, size_t leaf,
                     Answers& out, Timings& t) {
  const size_t n = queries.size() / 3;
  out.index.assign(n, 0);
  out.sq_dist_m2.assign(n, 0);
  const auto t0 = Clock::now();
  Tree tree(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(leaf));
  const auto t1 = Clock::now();
  for (size_t i = 0; i < n; ++i)
    tree.knnSearch(&queries[3 * i], 1, &out.index[i], &out.sq_dist_m2[i]);
  const auto t2 = Clock::now();
  t.build_ms.push_back(ms(t0, t1));
  t.query_ms.push_back(ms(t1, t2));
}

void write_answers(const std::string& path, const Answers& a) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(a.index.data()),
            static_cast<std::streamsize>(a.index.size() * sizeof(uint32_t)));
  out.write(reinterpret_cast<const char*>(a.sq_dist_m2.data()),
            static_cast<std::streamsize>(a.sq_dist_m2.size() * sizeof(float)));
  if (!out) throw std::runtime_error("cannot write " + path);
}

void print_row(size_t leaf, const Cloud& cloud, size_t queries, const Timings& t) {
  const int v = NANOFLANN_VERSION;
  std::printf(
      "{\"library\": \"nanoflann %d.%d.%d\", \"leaf_size\": %zu, \"points\": %zu, "
      "\"queries\": %zu, \"build_ms\": %.4f, \"build_ms_min\": %.4f, \"query_ms\": %.4f, "
      "\"query_ms_min\": %.4f, \"repetitions\": %zu}\n",
      v >> 8, (v >> 4) & 0xf, v & 0xf, leaf, cloud.kdtree_get_point_count(), queries,
      median(t.build_ms), *std::min_element(t.build_ms.begin(), t.build_ms.end()),
      median(t.query_ms), *std::min_element(t.query_ms.begin(), t.query_ms.end()),
      t.build_ms.size());
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s BASES.f32 QUERIES.f32 OUT_DIR [leaves=10,16,20,32] [reps=5]\n",
                 argv[0]);
    return 2;
  }
  try {
    Cloud cloud{read_points(argv[1])};
    const std::vector<float> queries = read_points(argv[2]);
    const std::string out_dir = argv[3];
    const std::vector<size_t> leaves = parse_leaves(argc > 4 ? argv[4] : "10,16,20,32");
    const int reps = argc > 5 ? std::max(1, std::atoi(argv[5])) : 5;
    std::vector<Answers> answers(leaves.size());
    std::vector<Timings> timings(leaves.size());
    for (int r = 0; r < reps; ++r)
      for (size_t k = 0; k < leaves.size(); ++k)
        build_and_query(cloud, queries, leaves[k], answers[k], timings[k]);
    for (size_t k = 0; k < leaves.size(); ++k) {
      write_answers(out_dir + "/answers_leaf" + std::to_string(leaves[k]) + ".bin", answers[k]);
      print_row(leaves[k], cloud, queries.size() / 3, timings[k]);
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nanoflann_peer: %s\n", e.what());
    return 1;
  }
}
