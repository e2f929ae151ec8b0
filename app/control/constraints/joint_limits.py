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
        # Both sides of every joint in one vector [to upper; to lower], so each operation runs once.
        self._margin = np.empty(2 * (nv - 6))
        self._a_max = np.concatenate([limits.a_max, limits.a_max])
        self._v_max = np.concatenate([limits.v_max, limits.v_max])
        self._step = limits.a_max * dt

    def bounds(self, state: KinematicState, v_prev: np.ndarray):
        """(lb, ub) from position and velocity limits, and (lb_acc, ub_acc) from the acceleration limits."""
        lim, dt, n = self.limits, self.dt, len(self._step)
        q = state.q[7:]
        m = self._margin
        np.subtract(lim.q_upper, q, out=m[:n])
        np.subtract(q, lim.q_lower, out=m[n:])
        np.maximum(m, 0.0, out=m)
        speed = np.minimum(braking_speed(m, self._a_max, dt), self.xi * m / dt)
        np.minimum(self._v_max, speed, out=speed)
        self.ub[6:] = speed[:n]
        np.negative(speed[n:], out=self.lb[6:])
        np.subtract(v_prev[6:], self._step, out=self.lb_acc[6:])
        np.add(v_prev[6:], self._step, out=self.ub_acc[6:])
        return self.lb, self.ub, self.lb_acc, self.ub_acc
