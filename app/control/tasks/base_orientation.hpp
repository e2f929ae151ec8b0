// BaseOrientationTask (mirrors base_orientation.py): e = log3(R^T R_des) (rad, base LOCAL frame, that of v[3:6]),
// J = [0 I_3 0], task J v = k_orientation e.
#pragma once

#include <pinocchio/spatial/explog.hpp>

#include "app/control/tasks/task_rows.hpp"

namespace orbit {

class BaseOrientationTask {
 public:
  BaseOrientationTask(int nv, double k_orientation) : k_orientation(k_orientation), J_(Matrix::Zero(3, nv)), target_(3) {
    J_.block<3, 3>(0, 3).setIdentity();
  }

  Eigen::Vector3d error_vector(const Eigen::Matrix3d& R_base) const {
    return pinocchio::log3(Eigen::Matrix3d(R_base.transpose() * R_des));
  }

  TaskRows rows(const KinematicState& state) {
    const Eigen::Vector3d e = error_vector(state.R_base);
    target_ = k_orientation * e;
    return TaskRows{&J_, &target_, std::sqrt(e.dot(e)), &J_, false, true};
  }

  double k_orientation;
  Eigen::Matrix3d R_des = Eigen::Matrix3d::Identity();

 private:
  Matrix J_;
  Vector target_;
};

}  // namespace orbit
