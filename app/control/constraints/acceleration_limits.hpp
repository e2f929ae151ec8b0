// AccelerationLimitConstraint (mirrors acceleration_limits.py): BOUNDS |v_i - v_prev,i| <= a_max dt on the joints
// (the base free), relaxed under ACCELERATION_LIMITS, first (widened where they miss the position/velocity box)
// and last (slacks).
#pragma once

#include <limits>

#include "app/control/constraints/constraint_rows.hpp"
#include "app/model/robot_model.hpp"

namespace orbit {

class AccelerationLimitConstraint {
 public:
  AccelerationLimitConstraint(const model::JointLimits& limits, int nv, double dt)
      : a_max(limits.a_max), dt(dt), lb(nv), ub(nv) {
    lb.setConstant(-std::numeric_limits<double>::infinity());
    ub.setConstant(std::numeric_limits<double>::infinity());
  }

  ConstraintRows rows(const KinematicState&, const Vector& v_prev) {
    for (Eigen::Index i = 0; i < a_max.size(); ++i) {
      const double step = a_max[i] * dt;
      lb[6 + i] = v_prev[6 + i] - step;
      ub[6 + i] = v_prev[6 + i] + step;
    }
    ConstraintRows r;
    r.kind = BOUNDS;
    r.lb = &lb;
    r.ub = &ub;
    r.relaxation = ACCELERATION_LIMITS;
    return r;
  }

  Vector a_max;
  double dt;
  Vector lb, ub;
};

}  // namespace orbit
