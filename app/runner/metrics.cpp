// RunBookkeeping: see metrics.hpp (and metrics.py, the reference).
#include "app/runner/metrics.hpp"

#include "app/model/attitude.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include <Eigen/Geometry>
#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/spatial/explog.hpp>

namespace orbit::runner {

using model::base_rotation;

RunBookkeeping::RunBookkeeping(const pinocchio::Model& model, model::CapsuleSet capsules)
    : model_(model), data_(model_), capsules_(std::move(capsules)), request_(false, true) {
  capsules_.check(model_);
  for (std::size_t k = 0; k < capsules_.size(); ++k) shapes_.push_back(capsules_.shape(k));
  for (auto [i, j] : capsules_.pairs) distance_.emplace_back(shapes_[i].get(), shapes_[j].get());
  oMc_.resize(capsules_.size());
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
    d_min = std::min(d_min, distance_[p](oMc_[i], oMc_[j], request_, result_));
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



}  // namespace orbit::runner
