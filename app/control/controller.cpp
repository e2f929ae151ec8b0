// HierarchicalController::step: see controller.hpp (and controller.py, the reference, step for step).
#include "app/control/controller.hpp"

#include <chrono>
#include <utility>

#include "app/model/momentum.hpp"

namespace orbit {

namespace {
double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

HierarchicalController::HierarchicalController(ControllerParameters parameters, int mode)
    : params(std::move(parameters)), mode(mode), state(params.robot.model, params.robot.camera_frame_id),
      orientation(model().nv, params.settings.k_orientation), visual(params.settings.lambda),
      posture(params.robot.q_d, params.settings.k_posture), hold_task(model().nv - 6), stroke(model().nv - 6),
      limits(params.robot.limits, model().nv, params.settings.dt, params.settings.xi),
      acceleration(params.robot.limits, model().nv, params.settings.dt),
      collision(params.capsules, params.settings.d_s, params.settings.d_activation, params.settings.xi,
                params.robot.limits.a_max, params.settings.dt, params.settings.brake_fraction),
      hierarchy(model().nv, params.settings.eps_primary), v_prev(Vector::Zero(model().nv)),
      d_prev(Vector::Zero(static_cast<Eigen::Index>(collision.n_pairs()))), v(Vector::Zero(model().nv)),
      constraints_(4) {}

void HierarchicalController::reset() {
  v_prev.setZero();
  has_d_prev = false;
}

void HierarchicalController::seed_targets(const Eigen::Ref<const Vector>& q, const RowMatrix* s) {
  state.update(q);
  orientation.R_des = state.R_base;
  if (s != nullptr) {
    visual.s_d = *s;
    visual.has_s_d = true;
  }
}

void HierarchicalController::step(const Eigen::Ref<const Vector>& q, const RowMatrix* s, const Vector* Z,
                                  bool all_visible, bool hold) {
  const ControllerSettings& settings = params.settings;
  const double t0 = now();
  state.update(q);
  const double t1 = now();
  constraints_[3] = collision.rows(state, has_d_prev ? &d_prev : nullptr, coll);
  d_prev = coll.d_all;
  has_d_prev = true;
  const double t2 = now();
  constraints_[0] = momentum.rows(state);
  constraints_[1] = limits.rows(state);
  constraints_[2] = acceleration.rows(state, v_prev);
  bool lost = false;
  const bool orientation_mode = mode == BASE_ORIENTATION || mode == REORIENT;
  TaskRows task1;
  if (hold)
    task1 = hold_task.rows(state);
  else if (stroking)
    task1 = stroke.rows(state);
  else if (orientation_mode)
    task1 = orientation.rows(state);
  else if (s == nullptr || !all_visible || !visual.has_s_d) {
    hold = lost = true;
    task1 = hold_task.rows(state);
  } else
    task1 = visual.rows(state, *s, *Z);
  TaskRows task2;
  const bool level2 = !(hold || stroking);
  if (level2) task2 = posture.rows(state);
  const double t3 = now();
  hierarchy.solve(task1, level2 ? &task2 : nullptr, settings.eps, constraints_, v_prev, settings.mu,
                  settings.mu_posture, res);
  const double t4 = now();

  if (res.failed) {
    decelerate();
    out.status = QP_FAILED;
  } else {
    v = res.v;
    out.status = hold ? HOLD : (res.relaxed.empty() ? OK : RELAXED);
  }
  v_prev = v;
  double error = task1.error;
  if ((hold || stroking) && orientation_mode) {
    error = orientation.rows(state).error;
  } else if (hold && s != nullptr && visual.has_s_d) {
    double sum = 0.0;
    for (Eigen::Index i = 0; i < s->rows(); ++i)
      for (int j = 0; j < 2; ++j) sum += ((*s)(i, j) - visual.s_d(i, j)) * ((*s)(i, j) - visual.s_d(i, j));
    error = std::sqrt(sum);
  }
  out.task_error = error;
  out.momentum_residual = (state.Ag * v).norm();
  out.min_distance = coll.min_distance;
  out.min_pair = coll.min_pair;
  out.relaxed = res.relaxed;
  out.features_visible = !lost;
  out.level2_failed = !res.level2_ok && !res.failed;
  out.failed = res.failed;
  out.t_kinematics = t1 - t0;
  out.t_collision = t2 - t1;
  out.t_tasks = t3 - t2;
  out.t_qp = t4 - t3;
}

void HierarchicalController::decelerate() {
  const auto n = model().nv - 6;
  v = v_prev;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double step = params.robot.limits.a_max[i] * params.settings.dt, vi = v[6 + i];
    const double braked = vi - std::min(std::max(vi, -step), step);
    v[6 + i] = std::min(std::max(braked, limits.lb[6 + i]), limits.ub[6 + i]);
  }
  v.head<6>() = model::base_velocity_from_momentum(state.Ag, v.tail(n));
}

}  // namespace orbit
