// base_velocity_from_momentum (mirrors momentum.py): v_b = -A_b^-1 A_j v_j, the base velocity (LOCAL) that keeps
// Ag [v_b; v_j] = 0, with A_b the locked-inertia block of Ag (always invertible).
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>

namespace orbit::model {

inline Eigen::Matrix<double, 6, 1> base_velocity_from_momentum(const Eigen::MatrixXd& Ag,
                                                               const Eigen::Ref<const Eigen::VectorXd>& v_j) {
  const Eigen::Matrix<double, 6, 6> A_b = Ag.leftCols<6>();
  return -A_b.partialPivLu().solve(Ag.rightCols(Ag.cols() - 6) * v_j);
}

}  // namespace orbit::model
