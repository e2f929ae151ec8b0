// What the nanobind modules (app.control._core, app.sim._sim_core, app.runner._metrics_core) share: arrays checked
// by name, and the capsules as capsule_arrays (capsules.py) hands them over, a dict of arrays, made the one
// CapsuleSet.
#pragma once

#include <sstream>
#include <string>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "app/model/capsules.hpp"

namespace orbit::model {

namespace nb = nanobind;

using Array1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

// `a` as n numbers, in place; ValueError naming `name` otherwise.
inline Eigen::Map<const Eigen::VectorXd> vector_of(const Array1& a, std::size_t n, const char* name) {
  if (a.shape(0) != n) {
    std::ostringstream msg;
    msg << name << ": expected " << n << " numbers, got " << a.shape(0);
    throw nb::value_error(msg.str().c_str());
  }
  return Eigen::Map<const Eigen::VectorXd>(a.data(), static_cast<Eigen::Index>(n));
}

template <class T>
T dict_item(const nb::dict& d, const char* key) {
  if (!d.contains(key)) throw nb::key_error(key);
  return nb::cast<T>(d[key]);
}

// `capsules`: joint (K), frame (K), jMc (K x 4 x 4), radius (K), length (K), pairs (P x 2); checked against `model`.
inline CapsuleSet capsules_from(const nb::dict& capsules, const pinocchio::Model& model) {
  using Ints = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
  const auto joint = dict_item<Ints>(capsules, "joint"), frame = dict_item<Ints>(capsules, "frame");
  const auto radius = dict_item<Array1>(capsules, "radius"), length = dict_item<Array1>(capsules, "length");
  const auto jMc = dict_item<nb::ndarray<const double, nb::shape<-1, 4, 4>, nb::c_contig, nb::device::cpu>>(
      capsules, "jMc");
  const auto pairs = dict_item<nb::ndarray<const int64_t, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>>(
      capsules, "pairs");
  const std::size_t K = radius.shape(0);
  if (joint.shape(0) != K || frame.shape(0) != K || length.shape(0) != K || jMc.shape(0) != K)
    throw nb::value_error("capsules: one parent joint, frame, 4x4 placement, radius and length each");
  CapsuleSet c;
  for (std::size_t k = 0; k < K; ++k) {
    c.joint.push_back(static_cast<pinocchio::JointIndex>(joint(k)));
    c.frame.push_back(static_cast<pinocchio::FrameIndex>(frame(k)));
    const Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>> H(jMc.data() + 16 * k);
    c.jMc.emplace_back(Eigen::Matrix3d(H.topLeftCorner<3, 3>()), Eigen::Vector3d(H.topRightCorner<3, 1>()));
    c.radius.push_back(radius(k));
    c.length.push_back(length(k));
  }
  for (std::size_t p = 0; p < pairs.shape(0); ++p)
    c.pairs.emplace_back(static_cast<int>(pairs(p, 0)), static_cast<int>(pairs(p, 1)));
  c.check(model);
  return c;
}

}  // namespace orbit::model
