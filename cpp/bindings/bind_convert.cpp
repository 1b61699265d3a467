#include <nanobind/nanobind.h>
namespace nb = nanobind;
void bind_convert(nb::module_& m) { (void)m; }
