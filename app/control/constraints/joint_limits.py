"""Joint position and velocity limits, as bounds on `v` (mirrored by joint_limits.hpp).

On each joint i (the base gets velocity bounds only, `|v_b| <= base_v_max`):
- position, braking form: `-u(q_i - q_min) <= v_i <= u(q_max - q_i)`, `u(m) = min(u_brake(m), xi m / dt)`, with
  `u_brake` the speed that can still stop at `a_max` before the limit (see `braking_speed`) and the damper
  `xi m / dt` (xi < 1) that approaches a limit geometrically instead of reaching it in one step: a joint pressed
  against its limit by one level and pulled off it by another then settles instead of bouncing every step;
- velocity: `|v_i| <= v_max`.
Rows: `BOUNDS`, never relaxed (`v = 0` meets them). The acceleration limits are their own unit
(acceleration_limits.py): the first constraint the hierarchy relaxes.
"""

from __future__ import annotations

import numpy as np

from app.control.constraints.braking import braking_speed
from app.control.constraints.constraint_rows import BOUNDS, ConstraintRows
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
        # Both sides of every joint in one vector [to upper; to lower], so each operation runs once.
        self._margin = np.empty(2 * (nv - 6))
        self._a_max = np.concatenate([limits.a_max, limits.a_max])
        self._v_max = np.concatenate([limits.v_max, limits.v_max])
        self._rows = ConstraintRows(BOUNDS, lb=self.lb, ub=self.ub)  # the same arrays, refreshed by `rows`

    def rows(self, state: KinematicState) -> ConstraintRows:
        """`lb <= v <= ub` from the position and velocity limits at `state.q`."""
        lim, dt, n = self.limits, self.dt, len(self.limits.a_max)
        q = state.q[7:]
        m = self._margin
        np.subtract(lim.q_upper, q, out=m[:n])
        np.subtract(q, lim.q_lower, out=m[n:])
        np.maximum(m, 0.0, out=m)
        speed = np.minimum(braking_speed(m, self._a_max, dt), self.xi * m / dt)
        np.minimum(self._v_max, speed, out=speed)
        self.ub[6:] = speed[:n]
        np.negative(speed[n:], out=self.lb[6:])
        return self._rows
