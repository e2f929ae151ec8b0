// HierarchicalController (mirrors controller.py): one call per control step. As Crocoddyl separates a model from
// its data, what the controller is made with (ControllerParameters: the robot, its capsules, the settings) stays
// as it was given; the controller is the workspace over it, and owns the state carried between steps: v_prev
// (acceleration limits), d_prev (the dampers' approach speeds), the mode, the targets and the gains. Everything
// else is recomputed from q and the measured features. The step writes v and every StepResult field into buffers
// allocated once.
#pragma once

#include <array>
#include <utility>
#include <vector>

#include "app/control/constraints/acceleration_limits.hpp"
#include "app/control/constraints/joint_limits.hpp"
#include "app/control/constraints/momentum.hpp"
#include "app/control/constraints/self_collision.hpp"
#include "app/control/hierarchy.hpp"
#include "app/control/tasks/base_orientation.hpp"
#include "app/control/tasks/posture.hpp"
#include "app/control/tasks/stroke.hpp"
#include "app/control/tasks/visual_servoing.hpp"
#include "app/model/capsules.hpp"
#include "app/model/robot_model.hpp"

namespace orbit {

enum Mode : int { BASE_ORIENTATION = 0, VISUAL_SERVOING = 1, REORIENT = 2 };
enum Status : int { OK = 0, RELAXED = 1, HOLD = 2, QP_FAILED = 3 };

// ControllerSettings (mirrors app/config/controller.py's): the fields the core reads.
struct ControllerSettings {
  double dt = 0.01, lambda = 1.0, k_posture = 1.0, k_orientation = 1.0, eps = 1e-3, mu = 0.05, mu_posture = 5.0,
         eps_primary = 1e-4, d_s = 0.03, d_activation = 0.15, xi = 0.5, brake_fraction = 0.25;
};

// Each field under its Python name (the binding's SETTINGS, in this order).
inline constexpr std::array<std::pair<const char*, double ControllerSettings::*>, 12> SETTINGS{{
    {"dt", &ControllerSettings::dt}, {"lambda_", &ControllerSettings::lambda},
    {"k_posture", &ControllerSettings::k_posture}, {"k_orientation", &ControllerSettings::k_orientation},
    {"eps", &ControllerSettings::eps}, {"mu", &ControllerSettings::mu}, {"mu_posture", &ControllerSettings::mu_posture},
    {"eps_primary", &ControllerSettings::eps_primary}, {"d_s", &ControllerSettings::d_s},
    {"d_activation", &ControllerSettings::d_activation}, {"xi", &ControllerSettings::xi},
    {"brake_fraction", &ControllerSettings::brake_fraction},
}};

// What a controller is made with, from one place (compiled.py's core_parameters).
struct ControllerParameters {
  model::RobotModel robot;
  model::CapsuleSet capsules;
  ControllerSettings settings;
};

// StepResult (mirrors types.py's): what one step decided, v apart (in `v`), the timing parts in seconds.
struct StepResult {
  int status = OK;
  double task_error = 0.0, momentum_residual = 0.0, min_distance = 0.0;
  std::vector<int> relaxed;
  bool features_visible = true, level2_failed = false, failed = false;
  double t_kinematics = 0.0, t_collision = 0.0, t_tasks = 0.0, t_qp = 0.0;
  int min_pair = -1;
};

class HierarchicalController {
 public:
  HierarchicalController(ControllerParameters parameters, int mode);
  HierarchicalController(const HierarchicalController&) = delete;  // the units hold references into `params`
  HierarchicalController& operator=(const HierarchicalController&) = delete;

  // features: s (N x 2) and Z (N) when given (null otherwise), all_visible their visibility.
  void step(const Eigen::Ref<const Vector>& q, const RowMatrix* s, const Vector* Z, bool all_visible, bool hold);
  void reset();  // v_prev = 0, no previous distances
  // Targets where the robot is: the orientation target the base's at q, the feature target s (when given).
  void seed_targets(const Eigen::Ref<const Vector>& q, const RowMatrix* s);
  const pinocchio::Model& model() const { return params.robot.model; }

  const ControllerParameters params;
  int mode;
  bool stroking = false;
  KinematicState state;
  BaseOrientationTask orientation;
  VisualServoingTask visual;
  PostureTask posture;
  HoldTask hold_task;
  StrokeTask stroke;
  MomentumConstraint momentum;
  JointLimitConstraint limits;
  AccelerationLimitConstraint acceleration;
  SelfCollisionConstraint collision;
  StrictHierarchy hierarchy;
  Vector v_prev, d_prev, v;
  bool has_d_prev = false;
  StepResult out;
  HierarchyResult res;
  CollisionRows coll;

 private:
  void decelerate();
  std::vector<ConstraintRows> constraints_;
};

}  // namespace orbit
