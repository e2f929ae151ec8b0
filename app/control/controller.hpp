// HierarchicalController's step (mirrors controller.py): one call per control step. State carried between steps,
// owned here: v_prev (acceleration limits), d_prev (the dampers' approach speeds), the mode, the targets and the
// gains. Everything else is recomputed from q and the measured features. The step writes v and every StepResult
// field into buffers allocated once.
#pragma once

#include <string>
#include <vector>

#include "app/control/constraints/joint_limits.hpp"
#include "app/control/constraints/self_collision.hpp"
#include "app/control/hierarchy.hpp"
#include "app/control/tasks/base_orientation.hpp"
#include "app/control/tasks/posture.hpp"
#include "app/control/tasks/stroke.hpp"
#include "app/control/tasks/visual_servoing.hpp"

namespace orbit {

enum Mode : int { BASE_ORIENTATION = 0, VISUAL_SERVOING = 1, REORIENT = 2 };
enum Status : int { OK = 0, RELAXED = 1, HOLD = 2, QP_FAILED = 3 };

struct ControllerSettings {
  double dt = 0.01, lambda = 1.0, k_posture = 1.0, k_orientation = 1.0, eps = 1e-3, mu = 0.05, mu_posture = 5.0,
         eps_primary = 1e-4, d_s = 0.03, d_activation = 0.15, xi = 0.5, brake_fraction = 0.25;
};

// What one step decided: StepResult's fields (v apart), with the timing parts in seconds.
struct StepOutput {
  int status = OK;
  double task_error = 0.0, momentum_residual = 0.0, min_distance = 0.0;
  std::vector<int> relaxed;
  bool features_visible = true, level2_failed = false, failed = false;
  double t_kinematics = 0.0, t_collision = 0.0, t_tasks = 0.0, t_qp = 0.0;
  int min_pair = -1;
};

class Controller {
 public:
  Controller(const pinocchio::Model& model, pinocchio::FrameIndex camera_frame, const JointLimits& limits,
             const Vector& q_d, const CapsuleArrays& capsules, const ControllerSettings& settings, int mode);

  // features: s (N x 2) and Z (N) when given (null otherwise), all_visible their visibility.
  void step(const Eigen::Ref<const Vector>& q, const RowMatrix* s, const Vector* Z, bool all_visible, bool hold);
  void reset();  // v_prev = 0, no previous distances

  pinocchio::Model model;
  ControllerSettings settings;
  int mode;
  bool stroking = false;
  KinematicState state;
  BaseOrientationTask orientation;
  VisualServoingTask visual;
  PostureTask posture;
  HoldTask hold_task;
  StrokeTask stroke;
  SelfCollisionConstraint collision;
  JointLimitConstraint limits;
  StrictHierarchy hierarchy;
  Vector v_prev, d_prev, v;
  bool has_d_prev = false;
  StepOutput out;
  HierarchyResult res;
  CollisionRows coll;

 private:
  void decelerate();
};

}  // namespace orbit
