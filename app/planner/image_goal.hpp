// The attitude an image target asks for (mirrors image_goal.py, the readable reference, held equal by
// tests/test_image_goal.py): the base attitude R whose camera, the whole robot turned rigidly about its centre of
// mass, sees the points P_k (world) at the features s_d. Levenberg-Marquardt on SO(3) from the 24 rotations of the
// cube about R_now (ROUGH iterations each), then the best KEPT to the bottom (FINE).
#pragma once

#include <pinocchio/fwd.hpp>  // first: it sets Boost.MPL's limits for Pinocchio's joint variants

#include <Eigen/Dense>

namespace orbit::planner {

struct ImageGoalResult {
  Eigen::Matrix3d R;
  double residual;  // |res| at R: the least feature error a rigid turn leaves (normalized)
  double turn;      // rad, from R_now
};

// points: N x 3 (world), s_d: N x 2; com (world), r and bRc: the camera from the CoM and its rotation (base frame).
ImageGoalResult image_goal(const Eigen::Matrix3d& R_now, const Eigen::Vector3d& com, const Eigen::Vector3d& r,
                           const Eigen::Matrix3d& bRc, const Eigen::MatrixXd& points, const Eigen::MatrixXd& s_d);

}  // namespace orbit::planner
