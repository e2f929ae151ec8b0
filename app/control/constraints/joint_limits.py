"""Joint position, velocity and acceleration limits, as bounds on `v`.

On each joint i (the base gets velocity bounds only):
- position, braking form: `-u(q_i - q_min) <= v_i <= u(q_max - q_i)`, `u(m) = min(u_brake(m), xi m / dt)`, with
  `u_brake` the speed that can still stop at `a_max` before the limit (see `braking_speed`) and the damper
  `xi m / dt` (xi < 1) that approaches a limit geometrically instead of reaching it in one step: a joint pressed
  against its limit by one level and pulled off it by another then settles instead of bouncing every step;
- velocity: `|v_i| <= v_max`;
- acceleration: `|v_i - v_prev,i| <= a_max dt`.
The acceleration bounds are kept separate: they are the first constraint the hierarchy relaxes.
"""

from __future__ import annotations

import numpy as np

from app.control.constraints import braking_speed
from app.control.kinematics import KinematicState
from app.model.robot_model import JointLimits


class JointLimitConstraint:
    def __init__(self, limits: JointLimits, nv: int, dt: float, xi: float = 0.5):
        self.limits = limits
        self.dt = dt
        self.xi = xi
        self.lb = np.empty(nv)
        self.ub = np.empty(nv)
        self.lb[:6] = -limits.base_v_max
        self.ub[:6] = limits.base_v_max
        self.lb_acc = np.full(nv, -np.inf)
        self.ub_acc = np.full(nv, np.inf)

    def bounds(self, state: KinematicState, v_prev: np.ndarray):
        """(lb, ub) from position and velocity limits, and (lb_acc, ub_acc) from the acceleration limits."""
        lim, dt = self.limits, self.dt
        q = state.q[7:]
        to_upper, to_lower = lim.q_upper - q, q - lim.q_lower
        up = np.minimum(braking_speed(to_upper, lim.a_max, dt), self.xi * np.maximum(to_upper, 0.0) / dt)
        down = np.minimum(braking_speed(to_lower, lim.a_max, dt), self.xi * np.maximum(to_lower, 0.0) / dt)
        self.ub[6:] = np.minimum(lim.v_max, up)
        self.lb[6:] = -np.minimum(lim.v_max, down)
        step = lim.a_max * dt
        self.lb_acc[6:] = v_prev[6:] - step
        self.ub_acc[6:] = v_prev[6:] + step
        return self.lb, self.ub, self.lb_acc, self.ub_acc
