// Live UDP: `udp://HOST:PORT` binds the data port (and the sensor's info port) on HOST, accepts
// datagrams only from the configured sensor address, and hands them over through a bounded
// queue filled by a receiver thread, so a slow consumer drops (and counts) packets instead of
// stalling the socket.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "lidarnn/source/source.hpp"

namespace lidarnn {

struct UdpOptions {
  int info_port = 0;             ///< 0: the default beside the data port (6699->7788, 2368->8308)
  std::string sensor_address;    ///< accept only this IPv4 source ("" = any, counted by address)
  double timeout_s = 0;          ///< end of stream after this long without a packet (0 = never)
  size_t queue_packets = 16384;  ///< between the receiver thread and the decoder
  int receive_buffer_bytes = 8 << 20;
  /// Polled about every 100 ms while waiting; returning true ends the stream (Ctrl-C).
  std::function<bool()> interrupted;
};

/// Live counters beyond SourceStats (also in Reader::stats as udp_*).
struct UdpCounters {
  int64_t rejected_source = 0;   ///< datagrams from another address than sensor_address
  int64_t queue_overflow = 0;    ///< dropped because the consumer fell behind
  int64_t kernel_drops = 0;      ///< dropped by the kernel (socket buffer full, SO_RXQ_OVFL)
  int64_t oversize = 0;          ///< larger than any sensor payload
};

/// Throws lidarnn::Error on a bad URI or when a port cannot be bound (what and where).
std::unique_ptr<PacketSource> open_udp(const std::string& uri, const UdpOptions& opt);

/// The live counters of a source made by open_udp (nullptr for other sources).
const UdpCounters* udp_counters(const PacketSource& src);

struct ReplayOptions {
  std::string dest_host = "127.0.0.1";
  std::string source_host;  ///< bind the sender here (e.g. 127.0.0.2 to play a foreign host)
  double rate = 1.0;        ///< 1 = the capture's own timing, 10 = ten times faster, 0 = flat out
  int port_offset = 0;      ///< added to every destination port (tests use free ports)
};

struct ReplayResult {
  int64_t sent = 0;
  double seconds = 0;
};

/// Sends every UDP payload of a capture (pcap/pcapng) to dest_host:dst_port, paced by the
/// capture time stamps. Throws lidarnn::Error on socket or file errors.
ReplayResult replay_udp(const std::string& capture_path, const ReplayOptions& opt);

}  // namespace lidarnn
