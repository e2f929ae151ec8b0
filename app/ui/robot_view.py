"""The robot's visual meshes, posed per link from the same Pinocchio model the controller uses."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import viser

from app.model.frames import wxyz_from_rotation
from app.model.meshes import visual_meshes
from app.model.robot_model import RobotModel


class RobotView:
    """One mesh node per visual geometry; `update(q)` sets their world poses (call inside `server.atomic()`).

    Meshes are decimated to `max_faces` each (400: 31k faces in all on G1, against 63k at 1500; a software-rendering
    browser at 1400 x 900 drew 6.9 frames a second with 300 faces a mesh, 4.9 with 1500) and cast no shadows: the
    browser may render on the CPU (SwiftShader), on the machine that runs the control loop.
    """

    def __init__(self, server: viser.ViserServer, robot: RobotModel, root: str = "/robot", max_faces: int = 400):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.geoms = []
        self.handles = []
        for k, mesh in enumerate(visual_meshes(robot, max_faces)):
            rgb = tuple(int(255 * c) for c in np.clip(mesh.rgba[:3], 0.15, 1.0))
            handle = server.scene.add_mesh_simple(f"{root}/{k}_{mesh.name}", mesh.vertices.astype(np.float32),
                                                  mesh.faces.astype(np.uint32), color=rgb, cast_shadow=False,
                                                  receive_shadow=False)
            self.geoms.append((mesh.parent_joint, mesh.placement))
            self.handles.append(handle)

    def update(self, q: np.ndarray) -> None:
        pin.forwardKinematics(self.model, self.data, q)
        for (joint, placement), handle in zip(self.geoms, self.handles, strict=True):
            M = self.data.oMi[joint] * placement
            handle.position = M.translation
            handle.wxyz = wxyz_from_rotation(M.rotation)

    def camera_pose(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.robot.camera_frame_id].copy()
