"""Everything the tasks and constraints read about the robot at one configuration, computed once per step."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.model.robot_model import RobotModel


class KinematicState:
    """Pinocchio quantities at `q`, refreshed by `update(q)`.

    - `Ag`: centroidal momentum matrix (6 x nv), `h = Ag v` = [linear; angular] about the CoM, world-aligned,
      for the base velocity in LOCAL (`pin.computeCentroidalMap`).
    - `J_world`: joint Jacobians in WORLD (filled by the same call); `joint_support[j]` masks the columns that move
      joint j, so that a point on a link gets its Jacobian without one Pinocchio call per point.
    - `oMc`, `J_cam`: camera optical frame pose and its LOCAL Jacobian (image features need LOCAL).
    """

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.q = robot.q_d.copy()
        self.joint_support = self._joint_support()
        self.Ag = np.zeros((6, robot.nv))
        self.J_world = np.zeros((6, robot.nv))
        self.J_cam = np.zeros((6, robot.nv))
        self.oMc = pin.SE3.Identity()
        self.R_base = np.eye(3)

    def _joint_support(self) -> np.ndarray:
        m = self.model
        support = np.zeros((m.njoints, m.nv), dtype=bool)
        for j in range(1, m.njoints):
            for k in m.supports[j]:
                if k > 0:
                    support[j, m.idx_vs[k] : m.idx_vs[k] + m.nvs[k]] = True
        return support

    def update(self, q: np.ndarray) -> None:
        m, d = self.model, self.data
        self.q = q.copy()
        self.Ag = pin.computeCentroidalMap(m, d, q)
        pin.updateFramePlacements(m, d)
        self.J_world = d.J
        fid = self.robot.camera_frame_id
        self.J_cam = pin.getFrameJacobian(m, d, fid, pin.LOCAL)
        self.oMc = d.oMf[fid]
        self.R_base = d.oMi[1].rotation

    def point_jacobian_along(
        self, joint_ids: np.ndarray, points: np.ndarray, normals: np.ndarray
    ) -> np.ndarray:
        """Rows `n^T J_p` (K x nv): the velocity along n of points p fixed to the given joints' bodies.

        With WORLD joint Jacobians `J = [J_v; J_w]` (velocity of the body point at the world origin), a point p
        moves at `J_v v + J_w v x p`, so `n^T J_p = [n; p x n]^T J`.
        """
        w = np.concatenate([normals, cross(points, normals)], axis=1)  # K x 6
        return (w @ self.J_world) * self.joint_support[joint_ids]


def base_velocity_from_momentum(Ag: np.ndarray, v_joints: np.ndarray) -> np.ndarray:
    """The base velocity (LOCAL, 6) that makes `Ag [v_b; v_j] = 0`: `v_b = -A_b^-1 A_j v_j`."""
    return -np.linalg.solve(Ag[:, :6], Ag[:, 6:] @ v_joints)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of K x 3 arrays (np.cross is several times slower on small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out
