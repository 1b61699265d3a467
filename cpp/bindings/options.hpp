// Option values from Python dicts, checked for type and range with the option's name in the
// error (lidarnn.Error), instead of nanobind's bare std::bad_cast or TypeError; and, from a
// config struct's visit_options list, its Python class, its options table and its dict parser.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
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

/// How one option's C++ type meets Python: its name in the options table, its value as a
/// Python object, and a Python value checked into it. Enums specialise this where they are
/// bound (the ICP metric and kernel are strings in Python).
template <class T>
struct OptionTraits {
  static const char* type_name() {
    if constexpr (std::is_same_v<T, bool>)
      return "bool";
    else if constexpr (std::is_integral_v<T>)
      return "int";
    else if constexpr (std::is_floating_point_v<T>)
      return "float";
    else
      return "str";
  }
  static nb::object get(const T& x) { return nb::cast(x); }
  static T parse(const std::string& key, nb::handle v) { return option<T>(key, v); }
};

/// An option that may be unset (None): the type of its value.
template <class T>
struct OptionTraits<std::optional<T>> {
  static const char* type_name() { return OptionTraits<T>::type_name(); }
  static nb::object get(const std::optional<T>& x) {
    return x ? OptionTraits<T>::get(*x) : nb::none();
  }
  static std::optional<T> parse(const std::string& key, nb::handle v) {
    if (v.is_none()) return std::nullopt;
    return OptionTraits<T>::parse(key, v);
  }
};

template <class F>
using field_t = std::decay_t<F>;

/// Calls f(field) on the option of `c` named `key`; false if there is none.
template <class Config, class F>
bool with_option(Config& c, const std::string& key, F&& f) {
  bool found = false;
  visit_options(c, [&](const char* name, auto& field, const char*) {
    if (!found && key == name) {
      found = true;
      f(field);
    }
  });
  return found;
}

/// The struct from a dict of its options by flat name (None: the default); an unknown key is a
/// lidarnn::Error "unknown <what>option 'key'".
template <class Config>
Config config_from_dict(const nb::dict& d, const std::string& what = "") {
  Config c;
  for (auto [k, v] : d) {
    const std::string key = nb::cast<std::string>(k);
    if (v.is_none()) continue;
    const bool known = with_option(c, key, [&](auto& field) {
      field = OptionTraits<field_t<decltype(field)>>::parse(key, v);
    });
    if (!known) throw lidarnn::Error("unknown " + what + "option '" + key + "'");
  }
  return c;
}

/// Every option of `c` by flat name, as Python values.
template <class Config>
nb::dict config_to_dict(Config& c) {
  nb::dict d;
  visit_options(c, [&](const char* name, auto& field, const char*) {
    d[name] = OptionTraits<field_t<decltype(field)>>::get(field);
  });
  return d;
}

/// (name, type, default, doc) of every option, in the list's order.
template <class Config>
nb::list options_table() {
  Config c;
  nb::list out;
  visit_options(c, [&](const char* name, auto& field, const char* doc) {
    using T = field_t<decltype(field)>;
    out.append(
        nb::make_tuple(name, OptionTraits<T>::type_name(), OptionTraits<T>::get(field), doc));
  });
  return out;
}

/// The property of option `key` (type T) of a config class.
template <class T, class Config>
void bind_option(nb::class_<Config>& cls, const char* key, const char* doc) {
  const std::string name = key;
  cls.def_prop_rw(
      key,
      [name](Config& c) {
        nb::object out;
        with_option(c, name, [&](auto& f) {
          if constexpr (std::is_same_v<field_t<decltype(f)>, T>) out = OptionTraits<T>::get(f);
        });
        return out;
      },
      [name](Config& c, nb::handle v) {
        with_option(c, name, [&](auto& f) {
          if constexpr (std::is_same_v<field_t<decltype(f)>, T>)
            f = OptionTraits<T>::parse(name, v);
        });
      },
      doc);
}

/// A Python class for a config struct: a property per option (checked as the dict parser
/// checks), keyword construction, to_dict() and a repr.
template <class Config>
nb::class_<Config> bind_config(nb::handle scope, const char* name) {
  nb::class_<Config> cls(scope, name);
  cls.def("__init__", [](Config* self,
                         const nb::kwargs& kw) { new (self) Config(config_from_dict<Config>(kw)); })
      .def("to_dict", [](Config& c) { return config_to_dict(c); })
      .def("__repr__", [name](Config& c) {
        return std::string(name) + "(" + nb::cast<std::string>(nb::repr(config_to_dict(c))) + ")";
      });
  Config probe;
  visit_options(probe, [&](const char* key, auto& field, const char* doc) {
    bind_option<field_t<decltype(field)>>(cls, key, doc);
  });
  return cls;
}

}  // namespace lidarnn_py
