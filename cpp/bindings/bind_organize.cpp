// _core.organize: the projection kernel; lidarnn.organize (Python) wraps it into a Frame.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/vector.h>

#include <optional>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/frame/organize.hpp"

namespace nb = nanobind;

namespace {

// Any array is accepted by the signature so that a wrong dtype or shape gets a ValueError
// (lidarnn::Error is _core.Error, a ValueError, see bind_io) saying what was expected, not
// nanobind's generic TypeError.
nb::dict organize_py(nb::ndarray<nb::ro> xyz, std::optional<std::vector<double>> vertical_deg,
                     int rings, int columns, double split_deg) {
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
  const std::vector<double> angles = vertical_deg.value_or(std::vector<double>{});

  auto* res = new lidarnn::OrganizeResult();
  nb::capsule owner(res, [](void* p) noexcept { delete static_cast<lidarnn::OrganizeResult*>(p); });
  {
    nb::gil_scoped_release unlocked;
    *res = lidarnn::organize(static_cast<const float*>(xyz.data()), n, angles, rings, columns,
                             split_deg);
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
  return out;
}

}  // namespace

void bind_organize(nb::module_& m) {
  m.attr("organize_max_cells") = lidarnn::kMaxOrganizeCells;
  m.def("organize", &organize_py, nb::arg("xyz"), nb::arg("vertical_deg").none(),
        nb::arg("rings"), nb::arg("columns"), nb::arg("split_deg"),
        "Project an (N, 3) float32 cloud onto a rings x columns grid. Returns a dict: xyz "
        "(R, C, 3) float32, valid (R, C) uint8, source_index (R, C) int32 (-1 empty), "
        "vertical_deg (R,), rings, columns, collisions, dropped.");
}
