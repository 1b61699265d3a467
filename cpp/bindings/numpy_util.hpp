// Moving C++ vectors into numpy arrays without a copy: the vector goes to the heap and a capsule
// owns it, so the array lives as long as Python holds it.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "lidarnn/error.hpp"
#include "lidarnn/icp/transform.hpp"

#include <Eigen/Geometry>
#include <initializer_list>
#include <string>
#include <vector>

namespace lidarnn_py {

namespace nb = nanobind;

template <typename T>
nb::ndarray<nb::numpy, T> to_numpy(std::vector<T>&& v, std::initializer_list<size_t> shape) {
  auto* heap = new std::vector<T>(std::move(v));
  nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::ndarray<nb::numpy, T>(heap->data(), shape.size(), shape.begin(), owner);
}

using Pose = nb::ndarray<const double, nb::shape<4, 4>, nb::c_contig, nb::device::cpu>;

/// A 4 x 4 rigid transform from numpy; throws lidarnn::Error unless finite, rigid, last row 0001.
inline Eigen::Isometry3d to_isometry(const Pose& pose) {
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = pose.data()[4 * r + c];
  if (const char* why = lidarnn::icp::rigid_violation(M))
    throw lidarnn::Error(std::string("pose ") + why);
  Eigen::Isometry3d T;
  T.matrix() = M;
  return T;
}

/// A transform as a 4 x 4 float64 numpy array (row-major).
inline nb::ndarray<nb::numpy, double> pose_to_numpy(const Eigen::Isometry3d& T) {
  std::vector<double> m(16);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m[4 * r + c] = T.matrix()(r, c);
  return to_numpy(std::move(m), {4, 4});
}

}  // namespace lidarnn_py
