// The robot as the compiled modules see it (mirrors robot_model.py): one loader for every module (the Pinocchio
// model from the text of Python's `model.saveToString()`), and RobotModel, what the controller reads of the robot:
// the model with its camera frame, the joint limits and the nominal posture q_d.
#pragma once

#include <string>

#include <pinocchio/fwd.hpp>  // first: it sets Boost.MPL's limits for Pinocchio's joint variants

#include <Eigen/Core>
#include <pinocchio/multibody/model.hpp>

namespace orbit::model {

// JointLimits (mirrors robot_model.JointLimits): per actuated joint (n = nv - 6), SI units, the position margin
// already in q_lower and q_upper.
struct JointLimits {
  Eigen::VectorXd q_lower, q_upper, v_max, a_max;
  double base_v_max = 0.0;
};

// The one model loader: a Pinocchio model from the text of Python's `model.saveToString()`.
pinocchio::Model load_model(const std::string& text);

// RobotModel (mirrors robot_model.RobotModel): every non-base joint has one dof, so joint i is q[7 + i], v[6 + i].
struct RobotModel {
  // Throws std::invalid_argument naming the first field of the wrong size.
  RobotModel(const std::string& model_text, pinocchio::FrameIndex camera_frame_id, JointLimits limits,
             Eigen::VectorXd q_d);

  pinocchio::Model model;
  pinocchio::FrameIndex camera_frame_id;
  JointLimits limits;
  Eigen::VectorXd q_d;
};

}  // namespace orbit::model
