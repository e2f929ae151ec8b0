"""Joint acceleration limits, as bounds on `v` around the previous command (mirrored by acceleration_limits.hpp).

On each joint i: `|v_i - v_prev,i| <= a_max dt` (`v_prev` is the controller's explicit state); the base is left
free (momentum decides it). They keep joint velocities from reversing or jumping from one step to the next, and
they make the braking bounds of the joint limits and the dampers stay feasible. Rows: `BOUNDS`, relaxed under
`acceleration_limits`, first of all (where they miss the position/velocity box, the least widening that meets it)
and last (slacks, when nothing else restores feasibility).
"""

from __future__ import annotations

import numpy as np

from app.control.constraints.constraint_rows import BOUNDS, ConstraintRows
from app.control.kinematics import KinematicState
from app.model.robot_model import JointLimits

RELAXATION = "acceleration_limits"


class AccelerationLimitConstraint:
    def __init__(self, limits: JointLimits, nv: int, dt: float):
        self.limits = limits
        self.dt = dt
        self.lb = np.full(nv, -np.inf)
        self.ub = np.full(nv, np.inf)
        self._step = limits.a_max * dt
        self._rows = ConstraintRows(BOUNDS, lb=self.lb, ub=self.ub, relaxation=RELAXATION)  # refreshed by `rows`

    def rows(self, state: KinematicState, v_prev: np.ndarray) -> ConstraintRows:
        """`v_prev - a_max dt <= v <= v_prev + a_max dt` on the joints."""
        np.subtract(v_prev[6:], self._step, out=self.lb[6:])
        np.add(v_prev[6:], self._step, out=self.ub[6:])
        return self._rows
