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
    - `oMc`, `J_cam`: camera optical frame pose and its LOCAL Jacobian (image features need LOCAL); computed on
      first use after `update`, since only visual servoing reads them.
    """

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.q = robot.q_d.copy()
        self.joint_support = self._joint_support()
        self.Ag = np.zeros((6, robot.nv))
        self.J_world = np.zeros((6, robot.nv))
        self.R_base = np.eye(3)
        self._camera: tuple[np.ndarray, pin.SE3] | None = (np.zeros((6, robot.nv)), pin.SE3.Identity())

    def _joint_support(self) -> np.ndarray:
        m = self.model
        support = np.zeros((m.njoints, m.nv))  # 0/1 as floats: multiplying by a float mask is faster
        for j in range(1, m.njoints):
            for k in m.supports[j]:
                if k > 0:
                    support[j, m.idx_vs[k] : m.idx_vs[k] + m.nvs[k]] = 1.0
        return support

    def update(self, q: np.ndarray) -> None:
        m, d = self.model, self.data
        self.q = q.copy()
        self.Ag = pin.computeCentroidalMap(m, d, q)
        self.J_world = d.J
        self.R_base = d.oMi[1].rotation
        self._camera = None

    def _camera_at_q(self) -> tuple[np.ndarray, pin.SE3]:
        if self._camera is None:
            m, d = self.model, self.data
            fid = self.robot.camera_frame_id
            pin.updateFramePlacement(m, d, fid)
            self._camera = (pin.getFrameJacobian(m, d, fid, pin.LOCAL), d.oMf[fid])
        return self._camera

    @property
    def J_cam(self) -> np.ndarray:
        return self._camera_at_q()[0]

    @property
    def oMc(self) -> pin.SE3:
        return self._camera_at_q()[1]

    def point_jacobian_along(
        self, joint_ids: np.ndarray, points: np.ndarray, normals: np.ndarray
    ) -> np.ndarray:
        """Rows `n^T J_p` (K x nv): the velocity along n of points p fixed to the given joints' bodies.

        With WORLD joint Jacobians `J = [J_v; J_w]` (velocity of the body point at the world origin), a point p
        moves at `J_v v + J_w v x p`, so `n^T J_p = [n; p x n]^T J`.
        """
        w = np.concatenate([normals, cross(points, normals)], axis=1)  # K x 6
        return (w @ self.J_world) * self.joint_support[joint_ids]


_CROSS_A = np.array([1, 2, 0, 2, 0, 1])
_CROSS_B = np.array([2, 0, 1, 1, 2, 0])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of K x 3 arrays (np.cross is several times slower on small arrays): all six
    products in one multiplication, then one subtraction."""
    t = a[:, _CROSS_A] * b[:, _CROSS_B]
    return t[:, :3] - t[:, 3:]
