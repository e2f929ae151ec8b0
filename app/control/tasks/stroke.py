"""A stroke as the primary task: the joints follow a gait's time-varying reference (level 1 in reorientation).

Error `e = q_ref(t) - q_j` (rad, joints only); Jacobian `J = [0_nx6  I_n]`.
Task `|| v_j - (v_ref(t) + k_track (q_ref(t) - q_j)) ||^2`: feed-forward along the loop plus a pull back onto it.
The base is left to momentum conservation (a hard constraint), which is what turns it.
"""

from __future__ import annotations

import math

import numpy as np

from app.control.kinematics import KinematicState
from app.control.tasks.task_rows import TaskRows


class StrokeTask:
    def __init__(self, nv: int, k_track: float = 10.0):
        self.k_track = k_track
        self._J = np.zeros((nv - 6, nv))
        self._J[:, 6:] = np.eye(nv - 6)
        self.q_ref = np.zeros(nv - 6)
        self.v_ref = np.zeros(nv - 6)

    def set_reference(self, q_ref: np.ndarray, v_ref: np.ndarray) -> None:
        self.q_ref = q_ref
        self.v_ref = v_ref

    def rows(self, state: KinematicState) -> TaskRows:
        e = self.q_ref - state.q[7:]
        return TaskRows(J=self._J, target=self.v_ref + self.k_track * e, error=math.sqrt(e @ e), joint_selector=True)
