// Option values from Python dicts, checked for type and range with the option's name in the
// error (lidarnn.Error), instead of nanobind's bare std::bad_cast or TypeError.
#pragma once

#include <nanobind/nanobind.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#include "lidarnn/error.hpp"

namespace lidarnn_py {

namespace nb = nanobind;

[[noreturn]] inline void bad_option(const std::string& key, const char* want, nb::handle v) {
  throw lidarnn::Error("option '" + key + "' must be " + want + ", got " +
                       nb::cast<std::string>(nb::repr(v)));
}

/// bool, integer (range of T; no bool, no float), float (int or float; finite unless
/// allow_inf), or string.
template <class T>
T option(const std::string& key, nb::handle v, bool allow_inf = false) {
  if constexpr (std::is_same_v<T, bool>) {
    if (!PyBool_Check(v.ptr())) bad_option(key, "True or False", v);
    return v.ptr() == Py_True;
  } else if constexpr (std::is_integral_v<T>) {
    const char* want = std::is_unsigned_v<T> ? "a non-negative integer" : "an integer";
    if (PyBool_Check(v.ptr()) || !PyLong_Check(v.ptr())) bad_option(key, want, v);
    if constexpr (std::is_unsigned_v<T>) {
      const unsigned long long x = PyLong_AsUnsignedLongLong(v.ptr());  // negative: an error
      if (PyErr_Occurred()) {
        PyErr_Clear();
        bad_option(key, want, v);
      }
      if (x > std::numeric_limits<T>::max()) bad_option(key, want, v);
      return static_cast<T>(x);
    } else {
      int overflow = 0;
      const long long x = PyLong_AsLongLongAndOverflow(v.ptr(), &overflow);
      if (overflow != 0 || x < static_cast<long long>(std::numeric_limits<T>::min()) ||
          x > static_cast<long long>(std::numeric_limits<T>::max()))
        bad_option(key, want, v);
      return static_cast<T>(x);
    }
  } else if constexpr (std::is_floating_point_v<T>) {
    if (PyBool_Check(v.ptr()) || !(PyFloat_Check(v.ptr()) || PyLong_Check(v.ptr())))
      bad_option(key, "a number", v);
    const double x = PyFloat_AsDouble(v.ptr());
    if (x == -1.0 && PyErr_Occurred()) {
      PyErr_Clear();
      bad_option(key, "a number", v);
    }
    if (std::isnan(x) || (!allow_inf && std::isinf(x))) bad_option(key, "a finite number", v);
    return static_cast<T>(x);
  } else {
    static_assert(std::is_same_v<T, std::string>);
    if (!PyUnicode_Check(v.ptr())) bad_option(key, "a string", v);
    return nb::cast<std::string>(v);
  }
}

/// A list, tuple or 1-D array of numbers, each checked as option<T> (numpy scalars as their
/// Python values); a string is not a list here.
template <class T>
std::vector<T> option_list(const std::string& key, nb::handle v) {
  if (PyUnicode_Check(v.ptr()) || PyBytes_Check(v.ptr()) || !PySequence_Check(v.ptr()))
    bad_option(key, "a list of numbers", v);
  const Py_ssize_t n = PySequence_Size(v.ptr());
  if (n < 0) {
    PyErr_Clear();
    bad_option(key, "a list of numbers", v);
  }
  std::vector<T> out;
  out.reserve(static_cast<size_t>(n));
  for (Py_ssize_t i = 0; i < n; ++i) {
    nb::object item = nb::steal(PySequence_GetItem(v.ptr(), i));
    if (!item.is_valid()) {
      PyErr_Clear();
      bad_option(key, "a list of numbers", v);
    }
    if (!PyFloat_Check(item.ptr()) && !PyLong_Check(item.ptr()) && !PyUnicode_Check(item.ptr()) &&
        nb::hasattr(item, "item"))
      item = item.attr("item")();  // numpy scalar -> float / int / bool
    out.push_back(option<T>(key + "[" + std::to_string(i) + "]", item));
  }
  return out;
}

}  // namespace lidarnn_py
