// The one list of NN engines. To add one: a class with the engines' call shape (a constructor
// over a BaseSet, query(q_world, n, QueryOptions, QueryResult)), and one entry below.
#include "lidarnn/nn/registry.hpp"

#include "lidarnn/error.hpp"
#include "lidarnn/nn/brute_force.hpp"
#include "lidarnn/nn/exact_search.hpp"
#include "lidarnn/nn/kdtree.hpp"
#include "lidarnn/nn/paper_search.hpp"

namespace lidarnn::nn {

namespace {

template <class E>
EngineParts parts(std::shared_ptr<const E> e) {
  EngineParts p;
  p.query = [e](const double* q, size_t n, const QueryOptions& o, QueryResult& r) {
    e->query(q, n, o, r);
  };
  p.object = std::move(e);
  return p;
}

}  // namespace

const std::vector<EngineEntry>& engines() {
  static const std::vector<EngineEntry> list = {
      {"exact", false,
       [](const BaseSet& set, const BuildOptions&, const void* reuse) {
         return parts(
             std::make_shared<const ExactSearch>(set, static_cast<const ExactSearch*>(reuse)));
       }},
      {"paper", false,
       [](const BaseSet& set, const BuildOptions& build, const void*) {
         auto e = std::make_shared<const PaperSearch>(set, build);
         EngineParts p = parts(e);
         p.query_frame = [e](const float* xyz, const uint8_t* valid, int rings, int columns,
                             const Eigen::Isometry3d& T, const QueryOptions& o, QueryResult& r) {
           e->query_frame(xyz, valid, rings, columns, T, o, r);
         };
         return p;
       }},
      {"kdtree", true,
       [](const BaseSet& set, const BuildOptions&, const void*) {
         return parts(std::make_shared<const KdTree>(set));
       }},
      {"brute", true,
       [](const BaseSet& set, const BuildOptions&, const void*) {
         return parts(std::make_shared<const BruteForce>(set));
       }},
  };
  return list;
}

std::vector<std::string> engine_names() {
  std::vector<std::string> names;
  for (const EngineEntry& e : engines()) names.push_back(e.name);
  return names;
}

const EngineEntry& find_engine(const std::string& name) {
  std::string known;
  for (const EngineEntry& e : engines()) {
    if (e.name == name) return e;
    known += (known.empty() ? "" : ", ") + e.name;
  }
  throw Error("unknown engine '" + name + "'; known: " + known);
}

}  // namespace lidarnn::nn
