// TaskRows (mirrors tasks/task_rows.py): least-squares rows J v ~= target for one level; `optimality` are the
// rows a lower level keeps equal (null: J itself).
#pragma once

#include "app/control/kinematics.hpp"

namespace orbit {

struct TaskRows {
  const Matrix* J = nullptr;  // null for a joint selector
  const Vector* target = nullptr;
  double error = 0.0;
  const Matrix* optimality = nullptr;
  bool joint_selector = false;  // J = [0 I]: the hierarchy skips the J N products
  bool exact_first = false;     // full row rank: try meeting it exactly in one QP first
};

}  // namespace orbit
