// Shared by the libFuzzer targets: the input as a file (the parsers under test open paths) and
// the one rule every target checks: bad bytes end in lidarnn::Error or counted warnings, never
// in a crash, a sanitizer report, a hang or another exception type.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

namespace lidarnn_fuzz {

/// Writes the input to a per-process file in /dev/shm (tmpfs: no disk I/O) and returns its path.
inline std::string as_file(const uint8_t* data, size_t size, const char* suffix) {
  static const std::string dir = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
  const std::string path = dir + "/lidarnn_fuzz_" + std::to_string(getpid()) + suffix;
  if (FILE* f = std::fopen(path.c_str(), "wb")) {
    if (size) std::fwrite(data, 1, size, f);
    std::fclose(f);
  }
  return path;
}

}  // namespace lidarnn_fuzz
