// The base's attitude read from q and its angle to a target (mirrors attitude.py): the runner's error figures and
// the rig's records both use it.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <pinocchio/spatial/explog.hpp>

namespace orbit::model {

/// R(q): the base rotation from Pinocchio's quaternion q[3:7] = (x, y, z, w).
inline Eigen::Matrix3d base_rotation(const Eigen::Ref<const Eigen::VectorXd>& q) {
  return Eigen::Quaterniond(q[6], q[3], q[4], q[5]).toRotationMatrix();
}

/// |log3(R(q)^T R_target)|: the base's angle to the target (rad).
inline double orientation_error(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Matrix3d& R_target) {
  return pinocchio::log3(Eigen::Matrix3d(base_rotation(q).transpose() * R_target)).norm();
}

}  // namespace orbit::model
