// JointLimitConstraint (mirrors joint_limits.py): BOUNDS on v from the position and velocity limits, never relaxed.
//   position, braking form: -u(q_i - q_min) <= v_i <= u(q_max - q_i), u(m) = min(u_brake(m), xi m / dt);
//   velocity |v_i| <= v_max; the base: |v_b| <= base_v_max.
#pragma once

#include <algorithm>

#include "app/control/constraints/braking.hpp"
#include "app/control/constraints/constraint_rows.hpp"
#include "app/model/robot_model.hpp"

namespace orbit {

class JointLimitConstraint {
 public:
  JointLimitConstraint(const model::JointLimits& limits, int nv, double dt, double xi = 0.5)
      : limits(limits), dt(dt), xi(xi), lb(nv), ub(nv) {
    lb.head<6>().setConstant(-limits.base_v_max);
    ub.head<6>().setConstant(limits.base_v_max);
  }

  ConstraintRows rows(const KinematicState& state) {
    const auto n = limits.a_max.size();
    for (Eigen::Index i = 0; i < n; ++i) {
      const double q = state.q[7 + i], a = limits.a_max[i];
      const double to_upper = std::max(limits.q_upper[i] - q, 0.0), to_lower = std::max(q - limits.q_lower[i], 0.0);
      ub[6 + i] = std::min(limits.v_max[i], std::min(braking_speed(to_upper, a, dt), xi * to_upper / dt));
      lb[6 + i] = -std::min(limits.v_max[i], std::min(braking_speed(to_lower, a, dt), xi * to_lower / dt));
    }
    ConstraintRows r;
    r.kind = BOUNDS;
    r.lb = &lb;
    r.ub = &ub;
    return r;
  }

  model::JointLimits limits;
  double dt, xi;
  Vector lb, ub;
};

}  // namespace orbit
