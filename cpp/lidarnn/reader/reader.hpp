// Source -> decoder -> frames: what `lidarnn.open` runs. Sensor auto-detection, port filtering,
// and buffering of data packets that arrive before the calibration (late DIFOP) live here, once
// for every sensor and source.
#pragma once

#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "lidarnn/frame/assembler.hpp"
#include "lidarnn/frame/frame.hpp"
#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/source/source.hpp"
#include "lidarnn/source/udp_source.hpp"

namespace lidarnn {

struct ReaderOptions {
  std::string sensor = "auto";
  DecoderOptions decoder;
  PcapOptions pcap;
  UdpOptions udp;
  size_t raw_payload_bytes = 0;  ///< raw payload files: 0 = recognise (1206 or 1248)
  double split_deg = 0;
  /// Data packets kept while waiting for the calibration packet; past this the documented
  /// default calibration is used (a counted warning). 60,000 RS-16 packets = 80 s.
  size_t calibration_wait_packets = 60000;
};

class Reader {
 public:
  Reader(std::unique_ptr<PacketSource> src, ReaderOptions opt);
  /// Next complete frame, or nullopt at the end of the source.
  std::optional<Frame> next();
  /// Every counter: source, packets by kind, decoder and frame warnings (see docs).
  Counters stats() const;
  std::string sensor() const { return decoder_ ? decoder_->model() : ""; }
  const Decoder* decoder() const { return decoder_.get(); }
  std::string describe() const { return src_->describe(); }
  const SourceStats& source_stats() const { return src_->stats(); }

 private:
  bool accept_port(const Packet& p) const;
  void handle(const Packet& p);
  void feed(const Packet& p);
  void count(PacketKind k);
  void replay_waiting();
  void on_calibrated();
  void end_of_stream();

  std::unique_ptr<PacketSource> src_;
  ReaderOptions opt_;
  std::unique_ptr<Decoder> decoder_;
  std::unique_ptr<FrameAssembler> frames_;
  std::deque<std::vector<uint8_t>> waiting_;     // data packets before calibration
  std::deque<Packet> waiting_meta_;
  std::vector<std::vector<uint8_t>> info_before_detect_;  // info packets before the model is known
  std::vector<Packet> info_meta_;
  Counters counts_;
  bool ended_ = false;
};

/// The decoder's ports for a live source: the URI's port is the data port (a different
/// msop_port is a clear error), the endpoint's info port the info port, unless set.
DecoderOptions with_udp_ports(DecoderOptions d, const UdpEndpoint& ep, const std::string& uri);

/// Opens a source by name: `udp://HOST:PORT` (live), a pcap/pcapng file, or a raw payload file
/// (ROS 2 bags are read in Python and fed through make_fed_source). Throws lidarnn::Error
/// saying what and where.
std::unique_ptr<Reader> open_reader(const std::string& uri, const ReaderOptions& opt);

}  // namespace lidarnn
