// The private compiled module lidarnn._core. Each area binds itself in its own file
// (bind_<area>.cpp) and is registered here, so a new area is a new file plus one line.
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>

#include <string>

#include "lidarnn/error.hpp"
#include "lidarnn/version.hpp"

namespace nb = nanobind;

void bind_io(nb::module_& m);
void bind_io_bench(nb::module_& m);
void bind_convert(nb::module_& m);
void bind_convert_bench(nb::module_& m);
void bind_sim(nb::module_& m);
void bind_organize(nb::module_& m);
void bind_nn(nb::module_& m);
void bind_nn_peak(nb::module_& m);
void bind_odometry(nb::module_& m);
void bind_hw(nb::module_& m);
nb::list reader_options_table();
nb::list odometry_options_table();

NB_MODULE(_core, m) {
  m.doc() = "lidarnn C++ core (private; use the lidarnn package)";
  m.attr("__version__") = lidarnn::kVersion;
  m.attr("build_info") = nb::make_tuple(LIDARNN_COMPILER, LIDARNN_CXX_FLAGS);
  bind_io(m);
  bind_io_bench(m);
  bind_convert(m);
  bind_convert_bench(m);
  bind_sim(m);
  bind_organize(m);
  bind_nn(m);
  bind_nn_peak(m);
  bind_odometry(m);
  bind_hw(m);
  m.def(
      "options",
      [](const std::string& which) {
        if (which == "reader") return reader_options_table();
        if (which == "odometry") return odometry_options_table();
        throw lidarnn::Error("options: 'reader' or 'odometry', got '" + which + "'");
      },
      nb::arg("which"),
      "(name, type, default, doc) of every option of a config, from its C++ visit_options list");
}
