"""Image-point visual servoing task (Hoffman et al. 2024, eq. 2-3).

Features `s` (N x 2 normalized points), error `e = s - s_d`.
Interaction matrix of a point (x, y) at depth Z, acting on the camera twist (v, w) in the camera frame:

    L = [[-1/Z, 0, x/Z, x y, -(1 + x^2), y],
         [0, -1/Z, y/Z, 1 + y^2, -x y, -x]]

Jacobian `J_s = L(s, Z) J_cam` with `J_cam` the camera frame's LOCAL Jacobian.
Task `J_s v = s_dot*`, `s_dot* = s_dot_d + lambda (s_d - s)`.
A lower level keeps `J_cam v` (6 rows, full rank) rather than `J_s v` (2N rows, rank 6 for 4 points).
"""

from __future__ import annotations

import numpy as np

from app.control.kinematics import KinematicState
from app.control.tasks.task_rows import TaskRows
from app.model.camera import FeatureMeasurement


def interaction_matrix(s: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Stacked point interaction matrices (2N x 6), rows ordered x0, y0, x1, y1, ..."""
    x, y = s[:, 0], s[:, 1]
    inv_z = 1.0 / Z
    L = np.zeros((len(s), 2, 6))
    L[:, 0, 0] = -inv_z
    L[:, 0, 2] = x * inv_z
    L[:, 0, 3] = x * y
    L[:, 0, 4] = -(1.0 + x * x)
    L[:, 0, 5] = y
    L[:, 1, 1] = -inv_z
    L[:, 1, 2] = y * inv_z
    L[:, 1, 3] = 1.0 + y * y
    L[:, 1, 4] = -x * y
    L[:, 1, 5] = -x
    return L.reshape(-1, 6)


class VisualServoingTask:
    def __init__(self, lambda_: float):
        self.lambda_ = lambda_
        self.s_d: np.ndarray | None = None  # N x 2
        self.s_dot_d: np.ndarray | None = None

    def error_vector(self, s: np.ndarray) -> np.ndarray:
        return (s - self.s_d).ravel()

    def rows(self, state: KinematicState, features: FeatureMeasurement) -> TaskRows:
        e = self.error_vector(features.s)
        J_s = interaction_matrix(features.s, features.Z) @ state.J_cam
        s_dot_star = -self.lambda_ * e
        if self.s_dot_d is not None:
            s_dot_star = s_dot_star + self.s_dot_d.ravel()
        return TaskRows(J=J_s, target=s_dot_star, error=float(np.linalg.norm(e)), optimality=state.J_cam)
