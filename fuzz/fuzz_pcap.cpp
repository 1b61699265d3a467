// A capture file through libpcap and the link-layer parser (pcap and pcapng, every link type
// lidarnn reads), then the reader: truncation, bad magic, lying lengths, foreign traffic.
#include <cstdint>

#include "fuzz_util.hpp"
#include "lidarnn/error.hpp"
#include "lidarnn/reader/reader.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = lidarnn_fuzz::as_file(data, size, ".pcap");
  lidarnn::ReaderOptions opt;
  opt.calibration_wait_packets = 50;
  try {
    auto reader = lidarnn::open_reader(path, opt);
    while (auto f = reader->next()) (void)f->valid_points();
    (void)reader->stats();
  } catch (const lidarnn::Error&) {
  }
  return 0;
}
