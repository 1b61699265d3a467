// Conversion kernels over numpy arrays: the float path, the fixed-point integer model and the
// float64 reference, with the tables built once per call from a calibration dict.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "lidarnn/convert/convert.hpp"
#include "lidarnn/error.hpp"
#include <chrono>

#include "numpy_util.hpp"

namespace nb = nanobind;
using namespace lidarnn;
using lidarnn_py::to_numpy;

namespace {

using U16 = nb::ndarray<const uint16_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using U8 = nb::ndarray<const uint8_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

Calibration calibration_from(const nb::dict& d) {
  Calibration c;
  c.vertical_deg = nb::cast<std::vector<double>>(d["vertical_deg"]);
  c.horizontal_deg = d.contains("horizontal_deg") && !d["horizontal_deg"].is_none()
                         ? nb::cast<std::vector<double>>(d["horizontal_deg"])
                         : std::vector<double>(c.vertical_deg.size(), 0.0);
  if (c.horizontal_deg.size() != c.vertical_deg.size())
    throw Error("calibration: horizontal_deg and vertical_deg differ in length");
  if (d.contains("distance_resolution_m"))
    c.distance_resolution_m = nb::cast<double>(d["distance_resolution_m"]);
  if (d.contains("rx_m")) c.rx_m = nb::cast<double>(d["rx_m"]);
  if (d.contains("rz_m")) c.rz_m = nb::cast<double>(d["rz_m"]);
  return c;
}

void check(const U16& raw, const U8& chan, const U16& az, const Calibration& cal) {
  if (raw.shape(0) != chan.shape(0) || raw.shape(0) != az.shape(0))
    throw Error("raw, channel and azimuth arrays must have the same length");
  for (size_t i = 0; i < chan.shape(0); ++i) {
    if (chan.data()[i] >= cal.channels()) throw Error("channel index beyond the calibration");
    if (az.data()[i] >= fixed::kAzimuthSteps) throw Error("azimuth_cdeg must be below 36000");
  }
}

}  // namespace

// shared with bind_hw.cpp
Calibration calibration_from_dict(const nb::dict& d) { return calibration_from(d); }

void bind_convert(nb::module_& m) {
  m.def("convert_float", [](U16 raw, U8 chan, U16 az, const nb::dict& calib) {
    const Calibration cal = calibration_from(calib);
    check(raw, chan, az, cal);
    const ConversionTables t = ConversionTables::build(cal);
    std::vector<float> out(3 * raw.shape(0));
    convert_float(t, raw.data(), chan.data(), az.data(), raw.shape(0), out.data());
    return to_numpy(std::move(out), {raw.shape(0), 3});
  });
  m.def("convert_fixed", [](U16 raw, U8 chan, U16 az, const nb::dict& calib) {
    const Calibration cal = calibration_from(calib);
    check(raw, chan, az, cal);
    const ConversionTables t = ConversionTables::build(cal);
    std::vector<int32_t> out(3 * raw.shape(0));
    convert_fixed(t, raw.data(), chan.data(), az.data(), raw.shape(0), out.data());
    return to_numpy(std::move(out), {raw.shape(0), 3});
  });
  m.def("convert_reference", [](U16 raw, U8 chan, U16 az, const nb::dict& calib) {
    const Calibration cal = calibration_from(calib);
    check(raw, chan, az, cal);
    std::vector<double> out(3 * raw.shape(0));
    for (size_t i = 0; i < raw.shape(0); ++i)
      convert_reference(cal, raw.data()[i], chan.data()[i], az.data()[i], &out[3 * i]);
    return to_numpy(std::move(out), {raw.shape(0), 3});
  });
  m.def(
      "read_angle_csv",
      [](const std::string& path, int channels) {
        const Calibration c = read_angle_csv(path, channels);
        nb::dict d;
        d["vertical_deg"] = c.vertical_deg;
        d["horizontal_deg"] = c.horizontal_deg;
        d["source"] = c.source;
        return d;
      },
      nb::arg("path"), nb::arg("channels") = 0);
}

// Throughput of the kernels on one core, timed in C++ so Python's overhead is not measured: a
// 16 x 1800 frame (28,800 points, the RS-16 at 10 Hz) converted repeatedly; returns the points/s
// of each repetition.
void bind_convert_bench(nb::module_& m) {
  m.def(
      "bench_convert",
      [](const std::string& path, const nb::dict& calib, int reps, size_t columns) {
        const Calibration cal = calibration_from(calib);
        const ConversionTables t = ConversionTables::build(cal);
        const size_t n = static_cast<size_t>(cal.channels()) * columns;
        std::vector<uint16_t> raw(n), az(n);
        std::vector<uint8_t> ch(n);
        uint32_t x = 12345;  // fixed-seed LCG: ranges 0.4..120 m, a few percent without return
        for (size_t i = 0; i < n; ++i) {
          x = x * 1664525u + 1013904223u;
          raw[i] = (x >> 28) == 0 ? 0 : static_cast<uint16_t>(80 + (x >> 8) % 24000);
          ch[i] = static_cast<uint8_t>(i % cal.channels());
          az[i] = static_cast<uint16_t>((i / cal.channels()) * 36000 / columns);
        }
        std::vector<float> f(3 * n);
        std::vector<int32_t> q(3 * n);
        std::vector<double> rates;
        nb::gil_scoped_release nogil;
        for (int r = 0; r < reps; ++r) {
          const auto t0 = std::chrono::steady_clock::now();
          constexpr int kInner = 20;
          for (int k = 0; k < kInner; ++k) {
            if (path == "float")
              convert_float(t, raw.data(), ch.data(), az.data(), n, f.data());
            else
              convert_fixed(t, raw.data(), ch.data(), az.data(), n, q.data());
          }
          const double s =
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
          rates.push_back(kInner * n / s);
        }
        return rates;
      },
      nb::arg("path"), nb::arg("calibration"), nb::arg("reps") = 50, nb::arg("columns") = 1800);
}
