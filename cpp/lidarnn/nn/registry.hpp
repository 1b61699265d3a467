// The NN engines by name: one entry each (registry.cpp), read by nn::Engine, the bindings
// (_core.engines()), the Python package and the CLI. Adding an engine is one entry there.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "lidarnn/nn/base_set.hpp"

namespace lidarnn::nn {

/// One engine built over a base set: its object and its queries.
struct EngineParts {
  std::shared_ptr<const void> object;  ///< the engine (what a later build may reuse)
  /// q_world: n x 3 row-major.
  std::function<void(const double*, size_t, const QueryOptions&, QueryResult&)> query;
  /// A whole organized frame with its pose, for an engine with a frame-native query (empty:
  /// Engine queries the frame's world points).
  std::function<void(const float*, const uint8_t*, int, int, const Eigen::Isometry3d&,
                     const QueryOptions&, QueryResult&)>
      query_frame;
};

struct EngineEntry {
  std::string name;
  bool needs_flat = false;  ///< reads BaseSet's flat arrays (BaseSet's `flat`)
  /// Builds the engine over `set` (which outlives it); reuse: the object of an earlier engine of
  /// this entry, or null.
  std::function<EngineParts(const BaseSet& set, const BuildOptions& build, const void* reuse)> make;
};

/// Every engine, the default ("exact") first.
const std::vector<EngineEntry>& engines();
/// Their names, in that order.
std::vector<std::string> engine_names();
/// The entry of that name; throws lidarnn::Error naming the known ones otherwise.
const EngineEntry& find_engine(const std::string& name);

}  // namespace lidarnn::nn
