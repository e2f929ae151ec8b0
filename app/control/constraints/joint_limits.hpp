// JointLimitConstraint (mirrors joint_limits.py): bounds on v.
//   position, braking form: -u(q_i - q_min) <= v_i <= u(q_max - q_i), u(m) = min(u_brake(m), xi m / dt);
//   velocity |v_i| <= v_max (the base: |v_b| <= base_v_max); acceleration |v_i - v_prev,i| <= a_max dt (kept
//   apart: the first constraint the hierarchy relaxes).
#pragma once

#include <limits>

#include "app/control/constraints/braking.hpp"
#include "app/control/kinematics.hpp"

namespace orbit {

struct JointLimits {
  Vector q_lower, q_upper, v_max, a_max;
  double base_v_max = 0.0;
};

class JointLimitConstraint {
 public:
  JointLimitConstraint(const JointLimits& limits, int nv, double dt, double xi = 0.5)
      : limits(limits), dt(dt), xi(xi), lb(nv), ub(nv), lb_acc(nv), ub_acc(nv) {
    lb.head<6>().setConstant(-limits.base_v_max);
    ub.head<6>().setConstant(limits.base_v_max);
    lb_acc.setConstant(-std::numeric_limits<double>::infinity());
    ub_acc.setConstant(std::numeric_limits<double>::infinity());
  }

  void bounds(const KinematicState& state, const Vector& v_prev) {
    const auto n = limits.a_max.size();
    for (Eigen::Index i = 0; i < n; ++i) {
      const double q = state.q[7 + i], a = limits.a_max[i], step = a * dt;
      const double to_upper = std::max(limits.q_upper[i] - q, 0.0), to_lower = std::max(q - limits.q_lower[i], 0.0);
      ub[6 + i] = std::min(limits.v_max[i], std::min(braking_speed(to_upper, a, dt), xi * to_upper / dt));
      lb[6 + i] = -std::min(limits.v_max[i], std::min(braking_speed(to_lower, a, dt), xi * to_lower / dt));
      lb_acc[6 + i] = v_prev[6 + i] - step;
      ub_acc[6 + i] = v_prev[6 + i] + step;
    }
  }

  JointLimits limits;
  double dt, xi;
  Vector lb, ub, lb_acc, ub_acc;
};

}  // namespace orbit
