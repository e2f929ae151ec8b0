// VisualServoingTask (mirrors visual_servoing.py; Hoffman et al. 2024, eq. 2-3): features s (N x 2), e = s - s_d;
// point interaction matrix at depth Z on the camera twist (v, w):
//   L = [[-1/Z, 0, x/Z, x y, -(1 + x^2), y], [0, -1/Z, y/Z, 1 + y^2, -x y, -x]],
// J_s = L J_cam (LOCAL), task J_s v = s_dot_d - lambda e; a lower level keeps J_cam v (6 rows, full rank).
#pragma once

#include "app/control/tasks/task_rows.hpp"

namespace orbit {

inline void interaction_matrix(const RowMatrix& s, const Vector& Z, Matrix& L) {
  const auto N = s.rows();
  L.setZero(2 * N, 6);
  for (Eigen::Index i = 0; i < N; ++i) {
    const double x = s(i, 0), y = s(i, 1), inv_z = 1.0 / Z[i];
    L(2 * i, 0) = -inv_z;
    L(2 * i, 2) = x * inv_z;
    L(2 * i, 3) = x * y;
    L(2 * i, 4) = -(1.0 + x * x);
    L(2 * i, 5) = y;
    L(2 * i + 1, 1) = -inv_z;
    L(2 * i + 1, 2) = y * inv_z;
    L(2 * i + 1, 3) = 1.0 + y * y;
    L(2 * i + 1, 4) = -x * y;
    L(2 * i + 1, 5) = -x;
  }
}

class VisualServoingTask {
 public:
  explicit VisualServoingTask(double lambda) : lambda(lambda) {}

  TaskRows rows(KinematicState& state, const RowMatrix& s, const Vector& Z) {
    const auto N = s.rows();
    e_.resize(2 * N);
    for (Eigen::Index i = 0; i < N; ++i) {
      e_[2 * i] = s(i, 0) - s_d(i, 0);
      e_[2 * i + 1] = s(i, 1) - s_d(i, 1);
    }
    interaction_matrix(s, Z, L_);
    const Matrix& J_cam = state.J_cam();
    J_s_.noalias() = L_ * J_cam;
    target_ = -lambda * e_;
    if (has_s_dot_d) target_ += s_dot_d;
    return TaskRows{&J_s_, &target_, e_.norm(), &J_cam, false, false};
  }

  double lambda;
  bool has_s_d = false, has_s_dot_d = false;
  RowMatrix s_d;   // N x 2
  Vector s_dot_d;  // 2N, rows x0, y0, x1, ...

 private:
  Vector e_, target_;
  Matrix L_, J_s_;
};

}  // namespace orbit
