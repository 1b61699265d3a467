// Where the real captures are: $LIDARNN_DATA, else ../shared/data beside the repository. Tests on
// real data skip when it is absent, but fail under CI (CI=true), where it must be present.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace lidarnn_test {

inline std::string data_dir() {
  if (const char* d = std::getenv("LIDARNN_DATA")) return d;
  return std::string(LIDARNN_SOURCE_DIR) + "/../shared/data";
}

inline bool in_ci() {
  const char* ci = std::getenv("CI");
  return ci && std::string(ci) == "true";
}

}  // namespace lidarnn_test

/// Path of a real data file, or skip (fail under CI) when it is absent.
#define LIDARNN_DATA_FILE(var, rel)                                             \
  const std::string var = lidarnn_test::data_dir() + "/" + (rel);               \
  if (!std::filesystem::exists(var)) {                                          \
    if (lidarnn_test::in_ci()) FAIL() << "real data missing under CI: " << var; \
    GTEST_SKIP() << "real data not found: " << var << " (set LIDARNN_DATA)";    \
  }
