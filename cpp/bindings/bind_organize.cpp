// _core.organize: the projection kernel; lidarnn.organize (Python) wraps it into a Frame.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/frame/organize.hpp"
#include "lidarnn/nn/base_set.hpp"

namespace nb = nanobind;

namespace {

// Any array is accepted by the signature so that a wrong dtype or shape gets a ValueError
// (lidarnn::Error is _core.Error, a ValueError, see bind_io) saying what was expected, not
// nanobind's generic TypeError.
// An optional int32 (N,) placement array (ring or column per point), checked like xyz.
const int32_t* placement(const std::optional<nb::ndarray<nb::ro>>& a, size_t n, const char* name) {
  if (!a) return nullptr;
  if (a->device_type() != nb::device::cpu::value || a->dtype() != nb::dtype<int32_t>() ||
      a->ndim() != 1 || a->shape(0) != n || (n > 1 && a->stride(0) != 1)) {
    throw lidarnn::Error(std::string("organize: ") + name + " must be a contiguous int32 array " +
                         "of one value per point (" + std::to_string(n) + ")");
  }
  return static_cast<const int32_t*>(a->data());
}

// The (N, 3) float32 C-contiguous points of an array, or a lidarnn::Error saying what is wrong.
size_t check_points(const nb::ndarray<nb::ro>& xyz) {
  if (xyz.device_type() != nb::device::cpu::value) {
    throw lidarnn::Error("organize: xyz must be a CPU array");
  }
  if (xyz.dtype() != nb::dtype<float>()) throw lidarnn::Error("organize: xyz must be float32");
  if (xyz.ndim() != 2 || xyz.shape(1) != 3) {
    std::string shape = "(";
    for (size_t i = 0; i < xyz.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(xyz.shape(i));
    if (xyz.ndim() == 1) shape += ",";
    throw lidarnn::Error("organize: xyz must have shape (N, 3), got " + shape + ")");
  }
  const size_t n = xyz.shape(0);
  if ((n > 0 && xyz.stride(1) != 1) || (n > 1 && xyz.stride(0) != 3)) {
    throw lidarnn::Error("organize: xyz must be C-contiguous");
  }
  return n;
}

template <class T>
nb::ndarray<nb::numpy, T, nb::shape<-1>> to_numpy(std::vector<T>&& v) {
  auto* owned = new std::vector<T>(std::move(v));
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::ndarray<nb::numpy, T, nb::shape<-1>>(owned->data(), {owned->size()}, owner);
}

nb::dict rows_from_laser_order_py(nb::ndarray<nb::ro> xyz, const std::vector<double>& row_deg) {
  const size_t n = check_points(xyz);
  lidarnn::LaserOrder order;
  {
    nb::gil_scoped_release unlocked;
    order = lidarnn::rows_from_laser_order(static_cast<const float*>(xyz.data()), n, row_deg);
  }
  nb::dict out;
  out["median_deg"] = to_numpy(std::move(order.median_deg));
  out["start_deg"] = order.start_deg;
  out["row"] = order.row.empty() ? nb::none() : nb::cast(to_numpy(std::move(order.row)));
  return out;
}

nb::dict organize_py(nb::ndarray<nb::ro> xyz, std::optional<std::vector<double>> vertical_deg,
                     int rings, int columns, double split_deg,
                     std::optional<nb::ndarray<nb::ro>> ring,
                     std::optional<nb::ndarray<nb::ro>> column, bool laser_order,
                     std::optional<double> laser_start_deg, int64_t azimuth_period_ns,
                     int64_t azimuth_start_ns) {
  const size_t n = check_points(xyz);
  if (azimuth_period_ns < 0) throw lidarnn::Error("organize: azimuth_period_ns must be >= 0");
  const std::vector<double> angles = vertical_deg.value_or(std::vector<double>{});
  if (laser_start_deg && !std::isfinite(*laser_start_deg)) {
    throw lidarnn::Error("organize: laser_start_deg must be finite");
  }
  const lidarnn::PointPlacement given{
      placement(ring, n, "ring"),
      placement(column, n, "column"),
      laser_order,
      laser_start_deg.value_or(std::numeric_limits<double>::quiet_NaN()),
      azimuth_period_ns,
      azimuth_start_ns};

  auto* res = new lidarnn::OrganizeResult();
  nb::capsule owner(res, [](void* p) noexcept { delete static_cast<lidarnn::OrganizeResult*>(p); });
  {
    nb::gil_scoped_release unlocked;
    *res = lidarnn::organize(static_cast<const float*>(xyz.data()), n, angles, rings, columns,
                             split_deg, given);
  }
  const size_t r = static_cast<size_t>(res->rings), c = static_cast<size_t>(res->columns);
  nb::dict out;
  out["xyz"] =
      nb::ndarray<nb::numpy, float, nb::shape<-1, -1, 3>>(res->xyz_m.data(), {r, c, 3}, owner);
  out["valid"] =
      nb::ndarray<nb::numpy, uint8_t, nb::shape<-1, -1>>(res->valid.data(), {r, c}, owner);
  out["source_index"] =
      nb::ndarray<nb::numpy, int32_t, nb::shape<-1, -1>>(res->source_index.data(), {r, c}, owner);
  out["vertical_deg"] =
      nb::ndarray<nb::numpy, double, nb::shape<-1>>(res->vertical_deg.data(), {r}, owner);
  out["rings"] = res->rings;
  out["columns"] = res->columns;
  out["collisions"] = res->collisions;
  out["dropped"] = res->dropped;
  out["invalid"] = res->invalid;
  out["laser_order"] = res->laser_order;
  out["start_deg"] = res->start_deg;
  out["stamp_ns"] = res->stamp_ns.empty()
                        ? nb::none()
                        : nb::cast(nb::ndarray<nb::numpy, int64_t, nb::shape<-1, -1>>(
                              res->stamp_ns.data(), {r, c}, owner));
  return out;
}

}  // namespace

void bind_organize(nb::module_& m) {
  m.attr("organize_max_cells") = lidarnn::kMaxOrganizeCells;
  m.def("rows_from_laser_order", &rows_from_laser_order_py, nb::arg("xyz"), nb::arg("row_deg"),
        "Rows of a scan stored laser after laser (KITTI): dict row (int32 (N,), or None when "
        "the points are not in laser order), median_deg (per laser), start_deg.");
  m.def(
      "estimate_vertical_deg",
      [](const std::vector<double>& elevation_deg, int rings) {
        if (rings < 0) throw lidarnn::Error("rings must be >= 0, got " + std::to_string(rings));
        nb::gil_scoped_release unlocked;
        return lidarnn::estimate_vertical_deg(elevation_deg, rings);
      },
      nb::arg("elevation_deg"), nb::arg("rings"),
      "The lasers' elevations (ascending, deg) from the points' elevations; rings 0: as many "
      "as show clear peaks.");
  m.def("organize", &organize_py, nb::arg("xyz"), nb::arg("vertical_deg").none(), nb::arg("rings"),
        nb::arg("columns"), nb::arg("split_deg"), nb::arg("ring").none() = nb::none(),
        nb::arg("column").none() = nb::none(), nb::arg("laser_order") = false,
        nb::arg("laser_start_deg").none() = nb::none(), nb::arg("azimuth_period_ns") = 0,
        nb::arg("azimuth_start_ns") = 0,
        "Project an (N, 3) float32 cloud onto a rings x columns grid (ring, column: int32 (N,) "
        "placement from the data, or None; laser_order: rows from it; azimuth_period_ns > 0: "
        "stamp_ns per cell from the azimuth). Returns a dict: xyz "
        "(R, C, 3) float32, valid (R, C) uint8, source_index (R, C) int32 (-1 empty), "
        "vertical_deg (R,), rings, columns, collisions, dropped.");
}
