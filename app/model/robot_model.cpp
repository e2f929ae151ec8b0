#include "app/model/robot_model.hpp"

#include <stdexcept>
#include <utility>

#include <pinocchio/serialization/model.hpp>

namespace orbit::model {

namespace {
void check_size(const Eigen::VectorXd& x, Eigen::Index n, const char* name) {
  if (x.size() != n)
    throw std::invalid_argument(std::string(name) + ": expected " + std::to_string(n) + " numbers, got " +
                                std::to_string(x.size()));
}
}  // namespace

pinocchio::Model load_model(const std::string& text) {
  pinocchio::Model model;
  model.loadFromString(text);
  return model;
}

RobotModel::RobotModel(const std::string& model_text, pinocchio::FrameIndex camera_frame_id_in, JointLimits limits_in,
                       Eigen::VectorXd q_d_in)
    : model(load_model(model_text)), camera_frame_id(camera_frame_id_in), limits(std::move(limits_in)),
      q_d(std::move(q_d_in)) {
  if (model.nv < 6) throw std::invalid_argument("model: no free-flyer base");
  if (camera_frame_id >= static_cast<pinocchio::FrameIndex>(model.nframes))
    throw std::invalid_argument("camera_frame: beyond the model's frames");
  const Eigen::Index n = model.nv - 6;
  check_size(limits.q_lower, n, "q_lower");
  check_size(limits.q_upper, n, "q_upper");
  check_size(limits.v_max, n, "v_max");
  check_size(limits.a_max, n, "a_max");
  check_size(q_d, model.nq, "q_d");
}

}  // namespace orbit::model
