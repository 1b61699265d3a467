// Source -> decoder -> frames: what `lidarnn.open` runs. Sensor auto-detection, port filtering,
// and buffering of data packets that arrive before the calibration (late DIFOP) live here, once
// for every sensor and source.
#pragma once

#include <deque>
#include <map>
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
  /// Data packets kept while waiting for the calibration packet; past this, or past
  /// calibration_wait_bytes, the documented default calibration is used (a counted warning,
  /// `calibration_wait_limit`). 60,000 RS-16 packets = 80 s.
  size_t calibration_wait_packets = 60000;
  /// The same wait in bytes (payloads and their bookkeeping): 60,000 RS-16 packets take about
  /// 80 MB, so this binds first only for larger packets.
  size_t calibration_wait_bytes = size_t{128} << 20;
};

/// Every user-facing reader option, each once, with its flat name (unique in the reader) and
/// doc: the bindings' Python class, options table and dict parser, the Python dataclass, YAML
/// file and CLI flags all come from this list.
template <class V>
void visit_options(ReaderOptions& o, V&& v) {
  v("sensor", o.sensor, "sensor model (lidarnn.sensors()) or 'auto'");
  v("split_deg", o.split_deg, "azimuth where a frame starts, deg");
  visit_options(o.decoder, v);
  visit_options(o.pcap, v);
  v("calibration_wait_packets", o.calibration_wait_packets,
    "data packets buffered while waiting for the calibration packet");
  v("calibration_wait_bytes", o.calibration_wait_bytes, "the same wait in bytes");
  v("raw_payload_bytes", o.raw_payload_bytes,
    "raw payload files: bytes per payload (0: recognised, 1206 / 1248)");
  visit_options(o.udp, v);
}

/// Info packets kept while no data packet has named the model yet (RoboSense DIFOPs do not):
/// the first ones are enough to calibrate; later ones are dropped and counted
/// (`info_before_detect_dropped`).
inline constexpr size_t kMaxInfoBeforeDetect = 16;

/// With --sensor forced, the first this many packets are also offered to every sensor's
/// detector: one the forced sensor's rejects and another's accepts is counted
/// (`sensor_override_looks_like_<name>`), the warning that a wrong override decodes garbage.
inline constexpr int kOverrideChecks = 64;

/// What the reader saw of the packets it could not decode (no sensor detected, a port not
/// listened to, or packets the decoder rejected): what a run that decodes nothing reports.
/// Bounded: the first kMaxPortsSeen destination ports are counted one by one, the rest
/// together under port -1.
struct UnknownTraffic {
  static constexpr size_t kMaxPortsSeen = 8;
  int64_t packets = 0;
  size_t bytes_min = 0, bytes_max = 0;
  std::map<int, int64_t> ports;  ///< destination port -> packets (0: a source without ports)
  void add(const Packet& p);
};

class Reader {
 public:
  Reader(std::unique_ptr<PacketSource> src, ReaderOptions opt);
  /// Next frame, or nullopt at the end of the source. Packets are decoded one at a time (also
  /// those replayed after a late calibration), so a frame comes out as soon as it is closed and
  /// at most the frames of one packet are ever queued.
  std::optional<Frame> next();
  /// Every counter: source, packets by kind, decoder and frame warnings (see docs).
  Counters stats() const;
  std::string sensor() const { return decoder_ ? decoder_->model() : ""; }
  const Decoder* decoder() const { return decoder_.get(); }
  std::string describe() const { return src_->describe(); }
  const SourceStats& source_stats() const { return src_->stats(); }
  const UnknownTraffic& unknown_traffic() const { return unknown_; }

 private:
  bool accept_port(const Packet& p) const;
  void handle(const Packet& p);
  void check_override(const Packet& p);
  void feed(const Packet& p);
  void count(PacketKind k);
  void wait_for_calibration(const Packet& p);
  void replay_one();
  void on_calibrated();
  void pull();
  void end_of_stream();

  struct Waiting {
    Packet meta;
    std::vector<uint8_t> bytes;
  };

  std::unique_ptr<PacketSource> src_;
  ReaderOptions opt_;
  std::unique_ptr<Decoder> decoder_;
  std::unique_ptr<FrameBuilder> frames_;
  std::deque<Waiting> waiting_;  // data packets before calibration, replayed one per step
  size_t waiting_bytes_ = 0;
  std::vector<Waiting> info_before_detect_;  // info packets before the model is known
  Counters counts_;
  UnknownTraffic unknown_;
  int override_checks_ = 0;  // packets offered to check_override so far
  bool ended_ = false, finished_ = false;
};

/// Throws lidarnn::Error naming the first option out of range (reader/options.cpp).
void check_reader_options(const ReaderOptions& o);

/// The decoder's ports for a live source: the URI's port is the data port (a different
/// data_port is a clear error), the endpoint's info port the info port, unless set.
DecoderOptions with_udp_ports(DecoderOptions d, const UdpEndpoint& ep, const std::string& uri);

/// Opens a source by name: `udp://HOST:PORT` (live), a pcap/pcapng file, or a raw payload file
/// (ROS 2 bags are read in Python and fed through make_fed_source). Throws lidarnn::Error
/// saying what and where.
std::unique_ptr<Reader> open_reader(const std::string& uri, const ReaderOptions& opt);

}  // namespace lidarnn
