// Live UDP: `udp://HOST:PORT` binds PORT on HOST as the data port (and the sensor's info port),
// accepts datagrams only from the configured sensor address, and hands them over through a queue
// bounded in entries and in bytes, filled by a receiver thread, so a slow consumer drops (and
// counts) packets instead of stalling the socket or growing without bound. The per-datagram path
// (filter, bound, queue) is UdpIntake, usable without sockets (tests, fuzz/fuzz_udp.cpp).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "lidarnn/source/source.hpp"

namespace lidarnn {

struct UdpOptions {
  int info_port = 0;  ///< 0: the default beside the data port (6699->7788, 2368->8308, 7502->7503)
  std::string sensor_address;  ///< accept only this IPv4 source ("" = any sender)
  /// End of stream after this long without an accepted datagram (one from sensor_address, of a
  /// sensor's size); rejected traffic does not keep the stream open. 0 = never.
  double timeout_s = 0;
  size_t queue_packets = 16384;  ///< between the receiver thread and the decoder
  /// The same queue's bound in bytes (payload + kUdpEntryOverheadBytes per datagram): 32 MiB
  /// holds the 16384 entries of 1248-byte payloads; past either bound a datagram is dropped
  /// and counted (udp_queue_overflow).
  size_t queue_bytes = size_t{32} << 20;
  int receive_buffer_bytes = 8 << 20;
  /// Polled about every 100 ms while waiting; returning true ends the stream (Ctrl-C).
  std::function<bool()> interrupted;
};

/// The user-facing options of UdpOptions (info_port is the decoder's, see with_udp_ports).
template <class V>
void visit_options(UdpOptions& u, V&& v) {
  v("sensor_address", u.sensor_address, "udp://: accept datagrams only from this IPv4 address");
  v("timeout_s", u.timeout_s,
    "udp://: end the stream after this long without a packet, s (0: never)");
  v("queue_packets", u.queue_packets, "udp://: packets queued between receiver thread and decoder");
  v("queue_bytes", u.queue_bytes, "udp://: bytes that queue may hold (payload + 96 per packet)");
}

/// Bytes a queued datagram costs beyond its payload (entry, allocator header), in queue_bytes.
constexpr size_t kUdpEntryOverheadBytes = 96;
/// Largest datagram accepted, the largest UDP payload over IPv4 (Ouster's lidar packets reach
/// 33,024 bytes, the others 1,248); a larger one is cut by the kernel and counted oversize.
constexpr size_t kUdpMaxPayloadBytes = 65507;

/// Live counters beyond SourceStats (also in Reader::stats as udp_*, except the peak).
struct UdpCounters {
  int64_t rejected_source = 0;  ///< datagrams from another address than sensor_address
  int64_t queue_overflow = 0;  ///< dropped at the queue's bound (entries or bytes): consumer behind
  int64_t kernel_drops = 0;    ///< dropped by the kernel (socket buffer full, SO_RXQ_OVFL)
  int64_t oversize = 0;        ///< larger than any sensor payload
  int64_t queue_peak_bytes = 0;  ///< the queue's high-water mark, in queue_bytes' measure
};

/// Where `udp://HOST:PORT` listens: HOST, PORT as the data port, and the info port
/// (opt.info_port, else the default beside a known data port, else 0 = none).
struct UdpEndpoint {
  uint32_t host = 0;  ///< host byte order
  int data_port = 0;
  int info_port = 0;
};
/// Throws lidarnn::Error on a bad URI (what and an example).
UdpEndpoint parse_udp_uri(const std::string& uri, const UdpOptions& opt);

/// One datagram as the socket gave it.
struct UdpDatagram {
  const uint8_t* data = nullptr;
  size_t size = 0;      ///< may exceed kUdpMaxPayloadBytes (counted oversize, not queued)
  uint32_t src_ip = 0;  ///< host byte order
  uint16_t src_port = 0, dst_port = 0;
  int64_t capture_ns = 0;
};

/// The receiver's per-datagram handling as a source: `receive` filters by sender and size and
/// queues within the bounds (thread-safe, called by the receiver thread); `next` hands the queue
/// on in arrival order, waiting while it is empty until timeout_s, interrupted or `finish`.
class UdpIntake : public PacketSource {
 public:
  virtual void receive(const UdpDatagram& d) = 0;
  /// No more datagrams: `next` returns false once the queue is empty.
  virtual void finish() = 0;
  virtual UdpCounters counters() const = 0;
};

/// An intake without sockets, for `uri` as parse_udp_uri reads it (tests and fuzzing inject
/// datagrams). Throws lidarnn::Error on bad options (sensor_address, queue bounds).
std::unique_ptr<UdpIntake> make_udp_intake(const std::string& uri, const UdpOptions& opt);

/// Throws lidarnn::Error on a bad URI or options, or when a port cannot be bound (in use by
/// another program or lidarnn: never shared, so no second receiver silently takes the traffic).
std::unique_ptr<PacketSource> open_udp(const std::string& uri, const UdpOptions& opt);

/// The live counters of a source made by open_udp or make_udp_intake (nullptr for others).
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
