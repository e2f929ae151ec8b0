"""Base orientation task.

Error `e = log3(R^T R_des)` (rad, in the base LOCAL frame, the frame of `v[3:6]`).
Jacobian `J = [0_3x3  I_3  0_3xn]`: the base angular velocity, LOCAL.
Task `J v = k_orientation e`: the base turns toward `R_des` at rate `k_orientation` (1/s).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from app.control.kinematics import KinematicState
from app.control.tasks.task_rows import TaskRows


class BaseOrientationTask:
    def __init__(self, nv: int, k_orientation: float):
        self.k_orientation = k_orientation
        self.R_des = np.eye(3)
        self._J = np.zeros((3, nv))
        self._J[:, 3:6] = np.eye(3)

    def error_vector(self, R_base: np.ndarray) -> np.ndarray:
        return pin.log3(R_base.T @ self.R_des)

    def rows(self, state: KinematicState) -> TaskRows:
        e = self.error_vector(state.R_base)
        return TaskRows(J=self._J, target=self.k_orientation * e, error=math.sqrt(e @ e), optimality=self._J,
                        exact_first=True)
