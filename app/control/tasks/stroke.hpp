// StrokeTask (mirrors stroke.py): a gait's reference as level 1, e = q_ref(t) - q_j, J = [0 I_n],
// task v_j = v_ref(t) + k_track e; the base is left to momentum conservation.
#pragma once

#include "app/control/tasks/task_rows.hpp"

namespace orbit {

class StrokeTask {
 public:
  explicit StrokeTask(int n, double k_track = 10.0)
      : k_track(k_track), q_ref(Vector::Zero(n)), v_ref(Vector::Zero(n)), target_(n) {}

  TaskRows rows(const KinematicState& state) {
    const Vector e = q_ref - state.q.tail(q_ref.size());
    target_ = v_ref + k_track * e;
    return TaskRows{nullptr, &target_, std::sqrt(e.dot(e)), nullptr, true, false};
  }

  double k_track;
  Vector q_ref, v_ref;

 private:
  Vector target_;
};

}  // namespace orbit
