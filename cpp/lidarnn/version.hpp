#pragma once
namespace lidarnn {
/// The core's version, from pyproject.toml through CMake (one place).
inline constexpr const char* kVersion = LIDARNN_VERSION;
}  // namespace lidarnn
