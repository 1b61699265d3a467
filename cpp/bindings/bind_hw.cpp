// lidarnn._core hardware twin: the integer model of the NN array and of the front end
// (converter, pose transform), and the writers of the RTL test benches' vector files.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "lidarnn/error.hpp"
#include "lidarnn/hw/array_model.hpp"
#include "lidarnn/hw/frame_model.hpp"
#include "lidarnn/convert/tables.hpp"
#include "numpy_util.hpp"

namespace nb = nanobind;
using namespace lidarnn;
using namespace lidarnn::hw;
using lidarnn_py::to_numpy;

lidarnn::Calibration calibration_from_dict(const nb::dict& d);  // bind_convert.cpp
void bind_hw_frame(nb::module_& m);

namespace {

using I32x3 = nb::ndarray<const int32_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using U32 = nb::ndarray<const uint32_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using U16g = nb::ndarray<const uint16_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using U8g = nb::ndarray<const uint8_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using U8 = nb::ndarray<const uint8_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Pose = nb::ndarray<const double, nb::shape<4, 4>, nb::c_contig, nb::device::cpu>;

template <typename T>
T get(const nb::dict& d, const char* k, T dflt) {
  return d.contains(k) ? nb::cast<T>(d[k]) : dflt;
}

ArrayParams params_from(const nb::dict& d) {
  ArrayParams p;
  p.rows = get(d, "rows", p.rows);
  p.lanes = get(d, "lanes", p.lanes);
  p.bases = get(d, "bases", p.bases);
  p.qfifo_depth = get(d, "qfifo_depth", p.qfifo_depth);
  p.rfifo_depth = get(d, "rfifo_depth", p.rfifo_depth);
  p.addr_bits = get(d, "addr_bits", p.addr_bits);
  p.check();
  return p;
}

ArrayConfig config_from(const nb::dict& d) {
  ArrayConfig c;
  c.nnt_enable = get(d, "nnt_enable", c.nnt_enable);
  c.nnt_mm2 = get<uint64_t>(d, "nnt_mm2", c.nnt_mm2);
  c.lookahead = get(d, "lookahead", c.lookahead);
  c.ready_period = get(d, "ready_period", c.ready_period);
  return c;
}

std::vector<fixed::Xyz32> xyz_from(const I32x3& a) {
  if (a.shape(1) != 3) throw Error("points must be (n, 3) int32 millimetres");
  std::vector<fixed::Xyz32> v(a.shape(0));
  for (size_t i = 0; i < v.size(); ++i) v[i] = {a(i, 0), a(i, 1), a(i, 2)};
  return v;
}

std::vector<BaseStore> bases_from(const std::vector<nb::tuple>& list) {
  std::vector<BaseStore> out;
  for (const nb::tuple& t : list) {
    if (t.size() != 3)
      throw Error("a base is (xyz_mm (n,3) int32, cell (n,) uint32, first_at uint32)");
    BaseStore s;
    s.xyz_mm = xyz_from(nb::cast<I32x3>(t[0]));
    U32 cell = nb::cast<U32>(t[1]), first = nb::cast<U32>(t[2]);
    s.cell.assign(cell.data(), cell.data() + cell.shape(0));
    s.first_at.assign(first.data(), first.data() + first.shape(0));
    out.push_back(std::move(s));
  }
  return out;
}

nb::tuple base_to_py(const BaseStore& s) {
  std::vector<int32_t> xyz(3 * s.xyz_mm.size());
  for (size_t i = 0; i < s.xyz_mm.size(); ++i) {
    xyz[3 * i] = s.xyz_mm[i].x;
    xyz[3 * i + 1] = s.xyz_mm[i].y;
    xyz[3 * i + 2] = s.xyz_mm[i].z;
  }
  const size_t n = s.xyz_mm.size();
  return nb::make_tuple(to_numpy(std::move(xyz), {n, 3}),
                        to_numpy(std::vector<uint32_t>(s.cell), {n}),
                        to_numpy(std::vector<uint32_t>(s.first_at), {s.first_at.size()}));
}

std::vector<ArrayQuery> queries_from(const U32& qid, const U32& pos, const I32x3& xyz) {
  if (qid.shape(0) != pos.shape(0) || qid.shape(0) != xyz.shape(0))
    throw Error("queries: qid, pos and xyz disagree in length");
  const std::vector<fixed::Xyz32> p = xyz_from(xyz);
  std::vector<ArrayQuery> q(p.size());
  for (size_t i = 0; i < q.size(); ++i) q[i] = {qid.data()[i], pos.data()[i], p[i]};
  return q;
}

nb::dict results_to_py(const std::vector<ArrayResult>& r, uint64_t cycles) {
  const size_t n = r.size();
  std::vector<uint32_t> qid(n), base(n), cell(n), comps(n);
  std::vector<uint64_t> d(n), cyc(n);
  std::vector<uint8_t> found(n);
  for (size_t i = 0; i < n; ++i) {
    qid[i] = r[i].qid;
    base[i] = r[i].base;
    cell[i] = r[i].cell;
    comps[i] = r[i].computations;
    d[i] = r[i].sq_dist_mm2;
    cyc[i] = r[i].cycle;
    found[i] = r[i].found;
  }
  nb::dict out;
  out["qid"] = to_numpy(std::move(qid), {n});
  out["found"] = to_numpy(std::move(found), {n});
  out["sq_dist_mm2"] = to_numpy(std::move(d), {n});
  out["base"] = to_numpy(std::move(base), {n});
  out["cell"] = to_numpy(std::move(cell), {n});
  out["computations"] = to_numpy(std::move(comps), {n});
  out["cycle"] = to_numpy(std::move(cyc), {n});
  out["cycles"] = cycles;
  return out;
}

// One frame as the hardware sees it: raw grid, conversion tables, quantized pose.
class HwFrame {
 public:
  HwFrame(U16g raw, U16g az, U8g valid, U8 channel_of_ring, const nb::dict& calib, Pose pose) {
    rings_ = static_cast<int>(raw.shape(0));
    columns_ = static_cast<int>(raw.shape(1));
    if (az.shape(0) != raw.shape(0) || az.shape(1) != raw.shape(1) ||
        valid.shape(0) != raw.shape(0) || valid.shape(1) != raw.shape(1) ||
        channel_of_ring.shape(0) != raw.shape(0))
      throw Error(
          "hw frame: raw, azimuth, valid (rings, columns) and channel_of_ring (rings,) disagree");
    raw_.assign(raw.data(), raw.data() + raw.size());
    az_.assign(az.data(), az.data() + az.size());
    valid_.assign(valid.data(), valid.data() + valid.size());
    chan_.assign(channel_of_ring.data(), channel_of_ring.data() + channel_of_ring.size());
    tables_ = ConversionTables::build(calibration_from_dict(calib));
    pose_ = quantize_pose(pose.data());
    slots_ = frame_slots(tables_, view());
  }
  FrameRaw view() const {
    return {rings_, columns_, raw_.data(), az_.data(), valid_.data(), chan_.data()};
  }
  nb::tuple base() const { return base_to_py(make_base(tables_, view(), pose_)); }
  nb::tuple queries() const {
    const std::vector<ArrayQuery> q = frame_queries(tables_, view(), pose_);
    std::vector<uint32_t> qid(q.size()), pos(q.size());
    std::vector<int32_t> xyz(3 * q.size());
    for (size_t i = 0; i < q.size(); ++i) {
      qid[i] = q[i].qid;
      pos[i] = q[i].pos;
      xyz[3 * i] = q[i].p_mm.x;
      xyz[3 * i + 1] = q[i].p_mm.y;
      xyz[3 * i + 2] = q[i].p_mm.z;
    }
    const size_t n = q.size();
    return nb::make_tuple(to_numpy(std::move(qid), {n}), to_numpy(std::move(pos), {n}),
                          to_numpy(std::move(xyz), {n, 3}));
  }
  /// row-major cells: converter output (sensor, mm) and transformed (world, mm); 0 where invalid
  nb::tuple points() const {
    const size_t cells = raw_.size();
    std::vector<int32_t> sensor(3 * cells, 0), world(3 * cells, 0);
    for (const ConvertIn& s : slots_) {
      if (!s.point) continue;
      const fixed::Xyz32 p = convert_slot(tables_, s), w = fixed::transform(pose_, p);
      int32_t* a = sensor.data() + 3 * s.qid;
      int32_t* b = world.data() + 3 * s.qid;
      a[0] = p.x;
      a[1] = p.y;
      a[2] = p.z;
      b[0] = w.x;
      b[1] = w.y;
      b[2] = w.z;
    }
    return nb::make_tuple(to_numpy(std::move(sensor), {cells, 3}),
                          to_numpy(std::move(world), {cells, 3}));
  }
  nb::dict simulate_top(const nb::dict& params, const std::vector<nb::tuple>& bases,
                        const nb::dict& config, const std::string& vec_dir) const {
    const ArrayParams p = params_from(params);
    const std::vector<BaseStore> b = bases_from(bases);
    const ArrayConfig c = config_from(config);
    ArrayRun run;
    {
      nb::gil_scoped_release unlock;
      run = hw::simulate_top(p, b, c, tables_, pose_, slots_);
      if (!vec_dir.empty()) write_top_vectors(vec_dir, p, b, c, tables_, pose_, slots_, run);
    }
    return results_to_py(run.results, run.cycles);
  }
  void write_convert(const std::string& dir) const { write_convert_vectors(dir, tables_, slots_); }
  void write_transform(const std::string& dir) const {
    std::vector<fixed::Xyz32> in;
    for (const ConvertIn& s : slots_)
      if (s.point) in.push_back(convert_slot(tables_, s));
    write_transform_vectors(dir, pose_, in);
  }
  nb::tuple pose_q() const {
    return nb::make_tuple(std::vector<int32_t>(pose_.r, pose_.r + 9),
                          std::vector<int32_t>(pose_.t, pose_.t + 3));
  }
  int rings() const { return rings_; }
  int columns() const { return columns_; }

 private:
  int rings_ = 0, columns_ = 0;
  std::vector<uint16_t> raw_, az_;
  std::vector<uint8_t> valid_, chan_;
  ConversionTables tables_;
  fixed::PoseQ pose_{};
  std::vector<ConvertIn> slots_;
};

}  // namespace

void bind_hw_frame(nb::module_& m) {
  nb::class_<HwFrame>(m, "HwFrame")
      .def(nb::init<U16g, U16g, U8g, U8, const nb::dict&, Pose>(), nb::arg("raw"),
           nb::arg("azimuth_cdeg"), nb::arg("valid"), nb::arg("channel_of_ring"),
           nb::arg("calibration"), nb::arg("pose"))
      .def("base", &HwFrame::base, "this frame stored as a base: (xyz_mm, cell, first_at)")
      .def("queries", &HwFrame::queries, "(qid, pos, xyz_mm) in storage order")
      .def("points", &HwFrame::points, "(sensor_mm, world_mm) per row-major cell")
      .def("simulate_top", &HwFrame::simulate_top, nb::arg("params"), nb::arg("bases"),
           nb::arg("config"), nb::arg("vec_dir") = "")
      .def("write_convert_vectors", &HwFrame::write_convert)
      .def("write_transform_vectors", &HwFrame::write_transform)
      .def("pose_q", &HwFrame::pose_q)
      .def_prop_ro("rings", &HwFrame::rings)
      .def_prop_ro("columns", &HwFrame::columns);
}

void bind_hw(nb::module_& m) {
  m.def("hw_pipe_depth", [] { return kArrayPipeDepth; });
  m.def(
      "hw_array_simulate",
      [](const nb::dict& params, const std::vector<nb::tuple>& bases, const nb::dict& config,
         U32 qid, U32 pos, I32x3 xyz, const std::string& vec_dir) {
        const ArrayParams p = params_from(params);
        const std::vector<BaseStore> b = bases_from(bases);
        const ArrayConfig c = config_from(config);
        const std::vector<ArrayQuery> q = queries_from(qid, pos, xyz);
        ArrayRun run;
        {
          nb::gil_scoped_release unlock;
          run = simulate_array(p, b, c, q);
          if (!vec_dir.empty()) write_array_vectors(vec_dir, p, b, c, q, run);
        }
        return results_to_py(run.results, run.cycles);
      },
      nb::arg("params"), nb::arg("bases"), nb::arg("config"), nb::arg("qid"), nb::arg("pos"),
      nb::arg("xyz"), nb::arg("vec_dir") = "",
      "Cycle-accurate model of nn_array; writes the test bench's vectors into vec_dir if given.");
  m.def(
      "hw_array_reference",
      [](const nb::dict& params, const std::vector<nb::tuple>& bases, const nb::dict& config,
         U32 qid, U32 pos, I32x3 xyz) {
        const ArrayParams p = params_from(params);
        const std::vector<BaseStore> b = bases_from(bases);
        const ArrayConfig c = config_from(config);
        const std::vector<ArrayQuery> q = queries_from(qid, pos, xyz);
        check_inputs(p, b, c, q);
        std::vector<ArrayResult> r(q.size());
        {
          nb::gil_scoped_release unlock;
          for (size_t i = 0; i < q.size(); ++i) r[i] = search_reference(p, b, c, q[i]);
        }
        return results_to_py(r, 0);
      },
      "The integer paper search without cycles (one result per query, in query order).");
  m.def("hw_brute_force_cycles", [](const nb::dict& params, uint64_t queries, uint64_t max_points) {
    return brute_force_cycles(params_from(params), queries, max_points);
  });
  bind_hw_frame(m);
}
