// Raw payload files: sensor payloads back to back with no framing (e.g. einride's VLP-16
// recording: 1206-byte payloads). The payload size is given or recognised from the content.
#pragma once

#include <memory>
#include <string>

#include "lidarnn/source/source.hpp"

namespace lidarnn {

/// `payload_bytes` 0 = recognise: 1206 (Velodyne, FF EE every 100 bytes) or 1248 (RoboSense
/// magic), and the file size must be a multiple of it (a short tail is counted as truncated).
/// Packets carry no ports, addresses or capture times (capture_ns = 0).
/// Throws lidarnn::Error if the file cannot be read or the size cannot be recognised.
std::unique_ptr<PacketSource> open_raw_payloads(const std::string& path, size_t payload_bytes = 0);

/// True if the file starts like a raw payload file (for `lidarnn.open`'s dispatch).
bool looks_like_raw_payloads(const std::string& path);

}  // namespace lidarnn
