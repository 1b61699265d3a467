// The live packet path without sockets: datagrams through the UDP intake (sender filter, size
// check, queue bounded in entries and bytes) into the reader (port rule of udp://HOST:PORT,
// decoders, frames). Input: byte 0 flags (bit 0: sensor_address 127.0.0.1; bits 1-2: the URI's
// port 6699 / 2368 / 7000 / 7000 with info port 7001), byte 1 queue_packets - 1, byte 2 the
// byte bound in 256-byte steps above the least, byte 3 the sensor; then datagrams of
// [u8 sender 127.0.0.x][u8 bit 0: to the info port][u16 length][payload] (little endian).
// All are received before the reader starts: the queue's bounds drop and count the rest.
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/reader/reader.hpp"
#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/source/udp_source.hpp"

namespace {

void check(bool ok) {
  if (!ok) std::abort();  // the intake's own accounting is wrong: a finding
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 4) return 0;
  static const char* kUris[] = {"udp://127.0.0.1:6699", "udp://127.0.0.1:2368",
                                "udp://127.0.0.1:7000", "udp://127.0.0.1:7000"};
  const int pick = (data[0] >> 1) & 3;
  const std::string uri = kUris[pick];
  lidarnn::ReaderOptions opt;
  if (data[0] & 1) opt.udp.sensor_address = "127.0.0.1";
  if (pick == 3) opt.udp.info_port = 7001;
  opt.udp.queue_packets = size_t{data[1]} + 1;
  opt.udp.queue_bytes =
      lidarnn::kUdpMaxPayloadBytes + lidarnn::kUdpEntryOverheadBytes + size_t{data[2]} * 256;
  const auto& reg = lidarnn::sensor_registry();
  std::vector<std::string> names = {"auto"};
  for (const auto& e : reg) names.push_back(e.name);
  opt.sensor = names[data[3] % names.size()];
  opt.calibration_wait_packets = 50;  // reach the default-calibration path too
  try {
    const lidarnn::UdpEndpoint ep = lidarnn::parse_udp_uri(uri, opt.udp);
    opt.decoder = lidarnn::with_udp_ports(opt.decoder, ep, uri);
    auto intake = lidarnn::make_udp_intake(uri, opt.udp);
    int64_t datagrams = 0;
    for (size_t pos = 4; pos + 4 <= size; ++datagrams) {
      lidarnn::UdpDatagram d;
      d.src_ip = 0x7F000000u | data[pos];
      d.dst_port =
          static_cast<uint16_t>((data[pos + 1] & 1) && ep.info_port ? ep.info_port : ep.data_port);
      size_t len = size_t(data[pos + 2] | (data[pos + 3] << 8));
      pos += 4;
      if (len > size - pos) len = size - pos;
      d.data = data + pos;
      d.size = len;
      d.src_port = 6699;
      d.capture_ns = int64_t(pos) * 1000;
      intake->receive(d);
      pos += len;
    }
    intake->finish();
    const lidarnn::UdpCounters c = intake->counters();
    check(c.queue_peak_bytes <= static_cast<int64_t>(opt.udp.queue_bytes));
    lidarnn::Reader reader(std::move(intake), opt);
    int64_t points = 0;
    while (auto f = reader.next()) points += f->valid_points();
    lidarnn::Counters st = reader.stats();
    const lidarnn::SourceStats& src = reader.source_stats();
    check(src.records == datagrams);
    check(src.udp_packets <= static_cast<int64_t>(opt.udp.queue_packets));
    check(src.udp_packets + st["udp_rejected_source"] + st["udp_oversize"] +
              st["udp_queue_overflow"] ==
          datagrams);
    (void)reader.describe();
    (void)points;
  } catch (const lidarnn::Error&) {
    // a clear error is a valid answer to bad input
  }
  return 0;
}
