// Reader options checked once, before a source is opened: a value out of range is a clear error
// naming the option, never silently used (a negative resolution, a range gate that keeps nothing,
// a port that cannot exist).
#include <cmath>
#include <string>

#include "lidarnn/error.hpp"
#include "lidarnn/reader/reader.hpp"

namespace lidarnn {

namespace {

constexpr size_t kMinQueueBytes = kUdpMaxPayloadBytes + kUdpEntryOverheadBytes;  // one datagram

[[noreturn]] void bad(const std::string& key, const std::string& want, double got) {
  std::string g = std::to_string(got);
  if (std::isnan(got)) g = "nan";
  throw Error("option '" + key + "' must be " + want + ", got " + g);
}

void check_port(const char* key, int port) {
  if (port < -1 || port > 65535)
    bad(key, "a UDP port (1..65535; -1: any; 0: the sensor's default)", port);
}

void check_decoder(const DecoderOptions& d) {
  const double res = d.distance_resolution_m;
  if (!(res == 0 || (res > 0 && res <= 1)))
    bad("distance_resolution_m", "in (0, 1] metres (0: the sensor's default)", res);
  if (!(d.min_range_m >= 0) || !std::isfinite(d.min_range_m))
    bad("min_range_m", "finite and >= 0", d.min_range_m);
  if (!(d.max_range_m >= 0) || !std::isfinite(d.max_range_m))
    bad("max_range_m", "finite and >= 0 (0: the sensor's default)", d.max_range_m);
  if (d.max_range_m > 0 && !(d.min_range_m < d.max_range_m))
    throw Error("options min_range_m (" + std::to_string(d.min_range_m) + ") and max_range_m (" +
                std::to_string(d.max_range_m) + "): the range gate keeps no point");
  if (d.time_source != "sensor" && d.time_source != "capture")
    throw Error("option 'time_source' must be 'sensor' or 'capture', got '" + d.time_source + "'");
  check_port("data_port", d.data_port);
  check_port("info_port", d.info_port);
  if (d.rx_m && (!std::isfinite(*d.rx_m) || std::abs(*d.rx_m) > 1))
    bad("rx_m", "finite and within 1 m of the rotation axis", *d.rx_m);
}

}  // namespace

void check_reader_options(const ReaderOptions& o) {
  check_decoder(o.decoder);
  if (!std::isfinite(o.split_deg) || std::abs(o.split_deg) >= 360)
    bad("split_deg", "finite and within (-360, 360) degrees", o.split_deg);
  if (o.pcap.user_layer_bytes < 0 || o.pcap.user_layer_bytes > 65535)
    bad("user_layer_bytes", "in 0..65535", o.pcap.user_layer_bytes);
  if (o.pcap.tail_layer_bytes < 0 || o.pcap.tail_layer_bytes > 65535)
    bad("tail_layer_bytes", "in 0..65535", o.pcap.tail_layer_bytes);
  if (o.raw_payload_bytes > 65535)
    bad("raw_payload_bytes", "a UDP payload size, 1..65535 (0: recognise 1206 / 1248)",
        static_cast<double>(o.raw_payload_bytes));
  if (!(o.udp.timeout_s >= 0) || !std::isfinite(o.udp.timeout_s))
    bad("timeout_s", "finite and >= 0 (0: never)", o.udp.timeout_s);
  if (o.udp.queue_packets < 1) bad("queue_packets", ">= 1", 0);
  if (o.udp.queue_bytes < kMinQueueBytes)
    bad("queue_bytes", ">= " + std::to_string(kMinQueueBytes) + " (the largest datagram)",
        static_cast<double>(o.udp.queue_bytes));
}

}  // namespace lidarnn
