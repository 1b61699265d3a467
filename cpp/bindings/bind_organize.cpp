#include <nanobind/nanobind.h>
namespace nb = nanobind;
void bind_organize(nb::module_& m) { (void)m; }
