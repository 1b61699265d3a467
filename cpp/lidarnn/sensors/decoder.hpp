// The decoder interface. A sensor is one implementation of `Decoder` in its own file plus one
// line in sensors/registry.cpp; everything downstream (frames, conversion, readers) only sees
// `Firing`s and a `Calibration`. Virtual dispatch is per packet, never per point.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "lidarnn/sensors/calibration.hpp"
#include "lidarnn/sensors/firing.hpp"
#include "lidarnn/sensors/packet.hpp"

namespace lidarnn {

/// Options common to all decoders; a value of 0 / empty means "the sensor's default".
struct DecoderOptions {
  std::string calibration_file;        ///< angle.csv or the sensor's own calibration file
  double distance_resolution_m = 0;    ///< override the distance unit (e.g. 0.01 for old RS-16)
  bool resolution_from_difop = false;  ///< RS-16: decide 0.5 / 1 cm from firmware bytes (heuristic)
  double min_range_m = 0, max_range_m = 0;  ///< range gate; 0 = the sensor's default
  std::string time_source =
      "sensor";                      ///< "sensor": clock in the packet; "capture": pcap/socket time
  int data_port = 0, info_port = 0;  ///< 0 = the sensor's default; -1 = any port
  std::optional<double> rx_m;        ///< lens offset override
  std::string metadata;              ///< Ouster: the sensor metadata JSON
};

/// The user-facing options of DecoderOptions, each once: v(flat name, field, doc); the
/// bindings build the Python classes, the options table and the dict parser from it.
template <class V>
void visit_options(DecoderOptions& d, V&& v) {
  v("calibration_file", d.calibration_file,
    "the sensor's calibration: RoboSense angle.csv (RS-16: 16 rows; Helios: 16 or 32 rows of "
    "vertical, horizontal deg), Velodyne YAML (velodyne_pointcloud's VLP16db.yaml, ...)");
  v("distance_resolution_m", d.distance_resolution_m,
    "override the distance unit, m (RS-16: 0.005, old firmware 0.01; 0: the sensor's)");
  v("resolution_from_difop", d.resolution_from_difop,
    "RS-16: choose 0.5 / 1 cm from the DIFOP firmware bytes");
  v("min_range_m", d.min_range_m, "range gate, lower end, m (0: the sensor's default)");
  v("max_range_m", d.max_range_m, "range gate, upper end, m (0: the sensor's default)");
  v("time_source", d.time_source, "'sensor' (clock in the packet) or 'capture' (capture time)");
  v("data_port", d.data_port, "data port (0: the sensor's default, RS-16 6699; -1: any)");
  v("info_port", d.info_port, "info port (0: the sensor's default, RS-16 7788)");
  v("rx_m", d.rx_m, "lens offset from the rotation axis, m (RS-16 default 0.03825)");
  v("metadata", d.metadata,
    "Ouster: the sensor metadata JSON (default: the capture's name with .json, if there)");
}

/// What became of one packet.
enum class PacketKind { kData, kInfo, kForeign, kMalformed };

/// Counted warnings, by name (printed by `lidarnn info`); every one is also a counter.
using Counters = std::map<std::string, int64_t>;

struct AssemblerConfig;
class FrameBuilder;

class FiringSink {
 public:
  virtual ~FiringSink() = default;
  virtual void on_firing(const Firing& f) = 0;
};

class Decoder {
 public:
  virtual ~Decoder() = default;
  virtual std::string model() const = 0;  ///< "rs16", ...
  virtual int channels() const = 0;
  /// Azimuth width of one column, 0.01 deg (the nominal step of one firing); may depend on the
  /// rpm, which is known from the info packet or measured from the first data packets.
  virtual int column_step_cdeg() const = 0;
  virtual double rpm() const = 0;
  /// Firings per data packet (to turn missing firings into missing packets).
  virtual int firings_per_packet() const = 0;
  virtual std::string return_mode() const = 0;  ///< "strongest", "last", "dual", "unknown"
  /// Calibration is known (from a file or an info packet): data packets can be decoded.
  virtual bool calibrated() const = 0;
  /// No info packet will come: fall back to documented defaults (counts a warning).
  virtual void use_default_calibration() = 0;
  virtual std::shared_ptr<const Calibration> calibration() const = 0;
  /// Decode one packet. Data packets call sink.on_firing once per firing (only when calibrated;
  /// the reader buffers them otherwise). Never throws on bad bytes: counts them.
  virtual PacketKind feed(const Packet& pkt, FiringSink& sink) = 0;
  /// Default UDP ports (data, info) of this sensor.
  virtual std::pair<int, int> default_ports() const = 0;
  /// A decoder that builds its frames itself returns its builder (fed through feed()'s sink);
  /// nullptr: the reader's FrameAssembler places the firings by azimuth.
  virtual std::unique_ptr<FrameBuilder> make_frame_builder(const AssemblerConfig& cfg) const;
  const Counters& counters() const { return counters_; }

 protected:
  void warn(const std::string& name, int64_t n = 1) { counters_[name] += n; }
  Counters counters_;
};

/// A registered sensor: how to recognise its packets and how to make its decoder.
struct SensorEntry {
  const char* name;
  const char* description;
  int data_port, info_port;  ///< default UDP destination ports
  /// True if the payload is this sensor's data or info packet (length, magic, model byte).
  bool (*detect)(const uint8_t* data, size_t size);
  std::unique_ptr<Decoder> (*make)(const DecoderOptions& opt);
};

const std::vector<SensorEntry>& sensor_registry();
/// Throws lidarnn::Error listing the known names if `name` is unknown.
const SensorEntry& find_sensor(const std::string& name);

}  // namespace lidarnn
