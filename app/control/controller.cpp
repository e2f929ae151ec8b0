// Controller::step: see controller.hpp (and controller.py, the reference, step for step).
#include "app/control/controller.hpp"

#include <chrono>

namespace orbit {

namespace {
double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

Controller::Controller(const pinocchio::Model& model_in, pinocchio::FrameIndex camera_frame, const JointLimits& lim,
                       const Vector& q_d, const CapsuleArrays& capsules, const ControllerSettings& s, int mode)
    : model(model_in), settings(s), mode(mode), state(model, camera_frame),
      orientation(model.nv, s.k_orientation), visual(s.lambda), posture(q_d, s.k_posture), hold_task(model.nv - 6),
      stroke(model.nv - 6),
      collision(capsules, s.d_s, s.d_activation, s.xi, lim.a_max, s.dt, s.brake_fraction),
      limits(lim, model.nv, s.dt, s.xi), hierarchy(model.nv, s.eps_primary), v_prev(Vector::Zero(model.nv)),
      d_prev(Vector::Zero(static_cast<Eigen::Index>(collision.n_pairs()))), v(Vector::Zero(model.nv)) {}

void Controller::reset() {
  v_prev.setZero();
  has_d_prev = false;
}

void Controller::step(const Eigen::Ref<const Vector>& q, const RowMatrix* s, const Vector* Z, bool all_visible,
                      bool hold) {
  const double t0 = now();
  state.update(q);
  const double t1 = now();
  collision.rows(state, has_d_prev ? &d_prev : nullptr, coll);
  d_prev = coll.d_all;
  has_d_prev = true;
  const double t2 = now();
  limits.bounds(state, v_prev);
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
  const HardConstraints c{&state.Ag, &coll.G, &coll.h, &coll.h_max, &limits.lb, &limits.ub, &limits.lb_acc,
                          &limits.ub_acc};
  const double t3 = now();
  hierarchy.solve(task1, level2 ? &task2 : nullptr, settings.eps, c, v_prev, settings.mu, settings.mu_posture, res);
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

void Controller::decelerate() {
  const auto n = model.nv - 6;
  v = v_prev;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double step = limits.limits.a_max[i] * settings.dt, vi = v[6 + i];
    const double braked = vi - std::min(std::max(vi, -step), step);
    v[6 + i] = std::min(std::max(braked, limits.lb[6 + i]), limits.ub[6 + i]);
  }
  v.head<6>() = base_velocity_from_momentum(state.Ag, v.tail(n));
}

}  // namespace orbit
