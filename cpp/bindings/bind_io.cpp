// lidarnn._core.Reader: a source read into organized frames (dicts of numpy arrays; the Python
// layer wraps them in lidarnn.Frame).
#include <memory>
#include <mutex>

#include <nanobind/nanobind.h>
#include <nanobind/stl/map.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "lidarnn/error.hpp"
#include "lidarnn/reader/reader.hpp"
#include "lidarnn/sensors/decoder.hpp"
#include "lidarnn/source/queue_source.hpp"
#include "lidarnn/source/udp_source.hpp"
#include "numpy_util.hpp"
#include "options.hpp"

namespace nb = nanobind;
using namespace lidarnn;
using lidarnn_py::to_numpy;

namespace {

ReaderOptions parse_options(const nb::dict& d) {
  return lidarnn_py::config_from_dict<ReaderOptions>(d);
}

/// Options that only a live source reads, given for a file: an error, not silently ignored.
void check_live_only(const std::string& uri, const nb::dict& d) {
  if (uri.rfind("udp://", 0) == 0) return;
  for (const char* key : {"sensor_address", "timeout_s", "queue_packets", "queue_bytes"})
    if (d.contains(key) && !d[key].is_none())
      throw Error(std::string("option '") + key +
                  "' applies to live sources (udp://HOST:PORT) "
                  "only, not to " +
                  uri);
}

nb::dict grid_dict(ReturnGrid&& g, size_t rings, size_t cols) {
  nb::dict d;
  d["xyz"] = to_numpy(std::move(g.xyz_m), {rings, cols, 3});
  d["valid"] = to_numpy(std::move(g.valid), {rings, cols});
  d["intensity"] = to_numpy(std::move(g.intensity), {rings, cols});
  d["raw_distance"] = to_numpy(std::move(g.raw_distance), {rings, cols});
  d["azimuth_cdeg"] = to_numpy(std::move(g.azimuth_cdeg), {rings, cols});
  d["stamp_ns"] = to_numpy(std::move(g.stamp_ns), {rings, cols});
  // what only some sensors measure: absent (None) elsewhere
  auto extra = [&](const char* key, auto&& v) {
    if (v.empty())
      d[key] = nb::none();
    else
      d[key] = to_numpy(std::move(v), {rings, cols});
  };
  extra("range_mm", g.range_mm);
  extra("signal", g.signal);
  extra("near_ir", g.near_ir);
  return d;
}

nb::dict calibration_dict(const Calibration& c) {
  nb::dict d;
  d["vertical_deg"] = c.vertical_deg;
  d["horizontal_deg"] = c.horizontal_deg;
  d["distance_resolution_m"] = c.distance_resolution_m;
  d["rx_m"] = c.rx_m;
  d["rz_m"] = c.rz_m;
  d["source"] = c.source;
  return d;
}

nb::dict frame_dict(Frame&& f) {
  const size_t r = f.rings, c = f.columns;
  nb::dict d;
  d["first"] = grid_dict(std::move(f.first), r, c);
  d["second"] = f.second ? nb::object(grid_dict(std::move(*f.second), r, c)) : nb::none();
  d["sensor"] = f.sensor;
  d["index"] = f.index;
  d["split_deg"] = f.split_cdeg / 100.0;
  d["column_step_deg"] = f.column_step_cdeg / 100.0;
  d["stamp_source"] = f.stamp_source;
  d["channel_of_ring"] = std::vector<int>(f.channel_of_ring.begin(), f.channel_of_ring.end());
  d["calibration"] = calibration_dict(*f.calibration);
  nb::dict meta;
  meta["firings"] = f.firings;
  meta["collisions"] = f.collisions;
  meta["duplicates"] = f.duplicates;
  meta["gap_firings"] = f.gap_firings;
  meta["convert_ns"] = f.convert_ns;
  meta["complete"] = f.complete;
  meta["stamp_ns"] = f.stamp_ns;
  meta["end_stamp_ns"] = f.end_stamp_ns;
  d["meta"] = meta;
  return d;
}

/// A Reader and the lock that serialises its calls: threads may share one stream, each frame
/// going to exactly one of them; stats() and the like wait for a next() in flight. The lock is
/// taken with the GIL released (next() re-takes the GIL to pull a bag's messages).
struct LockedReader {
  explicit LockedReader(Reader&& r) : reader(std::move(r)) {}
  Reader reader;
  std::mutex mu;
};

template <class F>
auto locked(LockedReader& s, F&& f) {
  nb::gil_scoped_release nogil;
  std::lock_guard<std::mutex> lock(s.mu);
  return f(s.reader);
}

// What the reader could not decode, for the message of a run that decodes nothing.
nb::dict traffic_dict(const UnknownTraffic& t) {
  nb::dict d, ports;
  d["packets"] = t.packets;
  d["bytes_min"] = t.bytes_min;
  d["bytes_max"] = t.bytes_max;
  for (const auto& [port, n] : t.ports) ports[nb::int_(port)] = n;
  d["ports"] = ports;
  return d;
}

}  // namespace

nb::list reader_options_table() { return lidarnn_py::options_table<ReaderOptions>(); }

void bind_io(nb::module_& m) {
  nb::exception<Error>(m, "Error", PyExc_ValueError);

  using lidarnn_py::bind_config;
  bind_config<DecoderOptions>(m, "DecoderOptions");
  bind_config<PcapOptions>(m, "PcapOptions");
  bind_config<UdpOptions>(m, "UdpOptions");
  bind_config<ReaderOptions>(m, "ReaderOptions")
      .def_rw("decoder", &ReaderOptions::decoder)
      .def_rw("pcap", &ReaderOptions::pcap)
      .def_rw("udp", &ReaderOptions::udp);

  nb::class_<LockedReader>(m, "Reader")
      .def(
          "__init__",
          [](LockedReader* self, const std::string& uri, const nb::dict& options) {
            check_live_only(uri, options);
            ReaderOptions o = parse_options(options);
            // live sources wait with the GIL released: let Ctrl-C end the stream
            o.udp.interrupted = [] {
              nb::gil_scoped_acquire gil;
              return PyErr_CheckSignals() != 0;
            };
            std::unique_ptr<Reader> r;
            {
              nb::gil_scoped_release nogil;  // opening a pipe waits for its writer
              r = open_reader(uri, o);
            }
            new (self) LockedReader(std::move(*r));
          },
          nb::arg("uri"), nb::arg("options") = nb::dict())
      .def_static(
          "fed",
          [](nb::object iterator, const nb::dict& options, const std::string& description) {
            // items: (payload bytes, capture_ns, dst_port); called with the GIL re-taken
            auto pull = [it = nb::borrow(iterator)](FedPacket& out) {
              nb::gil_scoped_acquire gil;
              PyObject* item = PyIter_Next(it.ptr());
              if (!item) {
                if (PyErr_Occurred()) throw nb::python_error();
                return false;
              }
              nb::tuple t = nb::steal<nb::tuple>(item);
              nb::bytes b = nb::cast<nb::bytes>(t[0]);
              const auto* d = static_cast<const uint8_t*>(b.data());
              out.payload.assign(d, d + b.size());
              out.capture_ns = nb::cast<int64_t>(t[1]);
              out.dst_port = nb::cast<uint16_t>(t[2]);
              return true;
            };
            check_live_only(description, options);
            const ReaderOptions o = parse_options(options);
            check_reader_options(o);  // open_reader checks its own; a fed source has none
            return new LockedReader(Reader(make_fed_source(pull, description), o));
          },
          nb::arg("iterator"), nb::arg("options"), nb::arg("description"),
          nb::rv_policy::take_ownership)
      .def("next",
           [](LockedReader& s) -> nb::object {
             std::optional<Frame> f = locked(s, [](Reader& r) { return r.next(); });
             if (PyErr_Occurred()) throw nb::python_error();  // Ctrl-C while waiting
             if (!f) return nb::none();
             return frame_dict(std::move(*f));
           })
      .def("stats", [](LockedReader& s) { return locked(s, [](Reader& r) { return r.stats(); }); })
      .def_prop_ro("sensor",
                   [](LockedReader& s) { return locked(s, [](Reader& r) { return r.sensor(); }); })
      .def("describe",
           [](LockedReader& s) { return locked(s, [](Reader& r) { return r.describe(); }); })
      .def("bytes_read",
           [](LockedReader& s) {
             return locked(s, [](Reader& r) { return r.source_stats().bytes_read; });
           })
      .def("unknown_traffic",
           [](LockedReader& s) {
             return traffic_dict(locked(s, [](Reader& r) { return r.unknown_traffic(); }));
           })
      .def("info", [](LockedReader& s) {
        struct Seen {
          std::string truncation;
          bool decoded = false;
          double rpm = 0, column_step_cdeg = 0;
          std::string return_mode;
          int channels = 0;
          std::shared_ptr<const Calibration> calibration;
        };
        const Seen v = locked(s, [](Reader& r) {
          Seen o;
          o.truncation = r.source_stats().truncation;
          if (const Decoder* dec = r.decoder()) {
            o.decoded = true;
            o.rpm = dec->rpm();
            o.return_mode = dec->return_mode();
            o.channels = dec->channels();
            o.column_step_cdeg = dec->column_step_cdeg();
            o.calibration = dec->calibration();
          }
          return o;
        });
        nb::dict d;
        d["truncation"] = v.truncation;
        if (v.decoded) {
          d["rpm"] = v.rpm;
          d["return_mode"] = v.return_mode;
          d["channels"] = v.channels;
          d["column_step_deg"] = v.column_step_cdeg / 100.0;
          d["calibration"] = calibration_dict(*v.calibration);
        }
        return d;
      });

  m.def("sensors", [] {
    std::vector<std::pair<std::string, std::string>> out;
    for (const auto& e : sensor_registry()) out.emplace_back(e.name, e.description);
    return out;
  });
}

// The decoding benchmark's floor: read every UDP payload of a capture and do nothing with it.
void bind_io_bench(nb::module_& m) {
  m.def(
      "replay_udp",
      [](const std::string& path, const std::string& dest_host, double rate, int port_offset,
         const std::string& source_host) {
        ReplayOptions o;
        o.dest_host = dest_host;
        o.rate = rate;
        o.port_offset = port_offset;
        o.source_host = source_host;
        nb::gil_scoped_release nogil;
        const ReplayResult r = replay_udp(path, o);
        return std::make_pair(r.sent, r.seconds);
      },
      nb::arg("path"), nb::arg("dest_host") = "127.0.0.1", nb::arg("rate") = 1.0,
      nb::arg("port_offset") = 0, nb::arg("source_host") = "");
  m.def("count_packets", [](const std::string& path) {
    nb::gil_scoped_release nogil;
    auto src = open_pcap(path);
    Packet p;
    int64_t n = 0, bytes = 0;
    while (src->next(p)) {
      ++n;
      bytes += static_cast<int64_t>(p.size);
    }
    return std::make_pair(n, bytes);
  });
}
