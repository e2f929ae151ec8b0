"""Postural attractor on the joints (level 2).

Error `e = q_d - q_j` (rad, joints only: no pull on the floating base).
Jacobian `J = [0_nx6  I_n]`.
Task `|| v_j - k_posture (q_d - q_j) ||^2`; the hierarchy adds `eps ||v||^2`.
"""

from __future__ import annotations

import math

import numpy as np

from app.control.kinematics import KinematicState
from app.control.tasks.task_rows import TaskRows


class PostureTask:
    def __init__(self, nv: int, q_d: np.ndarray, k_posture: float):
        self.k_posture = k_posture
        self.q_d = q_d.copy()
        self._J = np.zeros((nv - 6, nv))
        self._J[:, 6:] = np.eye(nv - 6)

    def rows(self, state: KinematicState) -> TaskRows:
        e = self.q_d[7:] - state.q[7:]
        return TaskRows(J=self._J, target=self.k_posture * e, error=math.sqrt(e @ e), joint_selector=True)


class HoldTask:
    """Come to rest: `J v = 0` on the joints. Used in place of the primary task when it cannot be trusted
    (features lost); the acceleration limits make it a deceleration, not a stop in one step."""

    def __init__(self, nv: int):
        self._J = np.zeros((nv - 6, nv))
        self._J[:, 6:] = np.eye(nv - 6)
        self._zero = np.zeros(nv - 6)

    def rows(self, state: KinematicState) -> TaskRows:
        return TaskRows(J=self._J, target=self._zero, error=0.0, joint_selector=True)
