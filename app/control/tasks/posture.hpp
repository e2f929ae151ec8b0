// PostureTask (mirrors posture.py): e = q_d - q_j (joints only), J = [0 I_n], task v_j = k_posture e (level 2).
// HoldTask: J v = 0 on the joints, come to rest (the acceleration limits make it a deceleration).
#pragma once

#include "app/control/tasks/task_rows.hpp"

namespace orbit {

class PostureTask {
 public:
  PostureTask(const Vector& q_d, double k_posture) : k_posture(k_posture), q_d(q_d), target_(q_d.size() - 7) {}

  TaskRows rows(const KinematicState& state) {
    const auto n = target_.size();
    const Vector e = q_d.tail(n) - state.q.tail(n);
    target_ = k_posture * e;
    return TaskRows{nullptr, &target_, std::sqrt(e.dot(e)), nullptr, true, false};
  }

  double k_posture;
  Vector q_d;

 private:
  Vector target_;
};

class HoldTask {
 public:
  explicit HoldTask(int n) : zero_(Vector::Zero(n)) {}
  TaskRows rows(const KinematicState&) const { return TaskRows{nullptr, &zero_, 0.0, nullptr, true, false}; }

 private:
  Vector zero_;
};

}  // namespace orbit
