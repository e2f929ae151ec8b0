#include "app/runner/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Geometry>
#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/spatial/explog.hpp>

namespace orbit::runner {

namespace {
Eigen::Matrix3d base_rotation(const Eigen::Ref<const Vector>& q) {
  return Eigen::Quaterniond(q[6], q[3], q[4], q[5]).toRotationMatrix();
}
}  // namespace

RunBookkeeping::RunBookkeeping(const pinocchio::Model& model, CapsulePairs capsules)
    : model_(model), data_(model_), capsules_(std::move(capsules)), request_(false, true) {
  const std::size_t n = capsules_.shape.size();
  if (capsules_.joint.size() != n || capsules_.jMc.size() != n)
    throw std::invalid_argument("RunBookkeeping: one joint and one placement per capsule");
  for (auto j : capsules_.joint)
    if (j >= static_cast<pinocchio::JointIndex>(model_.njoints))
      throw std::invalid_argument("RunBookkeeping: capsule joint index beyond the model's joints");
  capsules_.distance.clear();
  for (auto [i, j] : capsules_.pairs) {
    if (i < 0 || j < 0 || static_cast<std::size_t>(i) >= n || static_cast<std::size_t>(j) >= n)
      throw std::invalid_argument("RunBookkeeping: pair index beyond the capsules");
    capsules_.distance.emplace_back(capsules_.shape[i].get(), capsules_.shape[j].get());
  }
  oMc_.resize(n);
}

double RunBookkeeping::min_distance_placed() {
  for (std::size_t k = 0; k < oMc_.size(); ++k) {
    const pinocchio::SE3 M = data_.oMi[capsules_.joint[k]] * capsules_.jMc[k];
    oMc_[k].setTransform(M.rotation(), M.translation());
  }
  double d_min = INFINITY;
  for (std::size_t p = 0; p < capsules_.pairs.size(); ++p) {
    const auto [i, j] = capsules_.pairs[p];
    result_.clear();
    d_min = std::min(d_min, capsules_.distance[p](oMc_[i], oMc_[j], request_, result_));
  }
  return d_min;
}

double RunBookkeeping::min_distance(const Eigen::Ref<const Vector>& q) {
  pinocchio::forwardKinematics(model_, data_, q);
  return min_distance_placed();
}

void RunBookkeeping::reset(const Eigen::Ref<const Vector>& q0) {
  com0_ = pinocchio::centerOfMass(model_, data_, q0);  // forward kinematics too: oMi at q0
  turn_.setZero();
  com_drift_ = 0.0;
  min_all_pairs_ = min_distance_placed();
}

void RunBookkeeping::step(const Eigen::Ref<const Vector>& q, const Eigen::Ref<const Vector>& q_next) {
  turn_ += pinocchio::log3(Eigen::Matrix3d(base_rotation(q).transpose() * base_rotation(q_next)));
  com_drift_ = std::max(com_drift_, (pinocchio::centerOfMass(model_, data_, q_next) - com0_).norm());
  min_all_pairs_ = std::min(min_all_pairs_, min_distance_placed());
}

double RunBookkeeping::orientation_error(const Eigen::Ref<const Vector>& q, const Eigen::Matrix3d& R_target) {
  return pinocchio::log3(Eigen::Matrix3d(base_rotation(q).transpose() * R_target)).norm();
}

}  // namespace orbit::runner
