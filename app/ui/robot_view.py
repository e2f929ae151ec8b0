"""The robot's visual meshes, posed per link from the same Pinocchio model the controller uses."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import trimesh
import viser

from app.model.frames import wxyz_from_rotation
from app.model.robot_model import RobotModel


def _load_mesh(path: str, scale: np.ndarray, max_faces: int) -> trimesh.Trimesh:
    mesh = trimesh.load(path, force="mesh")
    mesh.apply_scale(scale)
    if len(mesh.faces) > max_faces:
        import fast_simplification

        reduction = 1.0 - max_faces / len(mesh.faces)
        v, f = fast_simplification.simplify(mesh.vertices, mesh.faces, target_reduction=reduction)
        mesh = trimesh.Trimesh(v, f, process=False)
    return mesh


class RobotView:
    """One mesh node per visual geometry; `update(q)` sets their world poses (call inside `server.atomic()`).

    Meshes are decimated to `max_faces` each and cast no shadows: the browser may render on the CPU (SwiftShader),
    on the machine that runs the control loop.
    """

    def __init__(self, server: viser.ViserServer, robot: RobotModel, root: str = "/robot", max_faces: int = 1500):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        geom = pin.buildGeomFromUrdf(self.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                     package_dirs=[str(robot.package_dir)])
        self.geoms = []
        self.handles = []
        for k, obj in enumerate(geom.geometryObjects):
            if not obj.meshPath:
                continue
            mesh = _load_mesh(obj.meshPath, obj.meshScale, max_faces)
            rgb = tuple(int(255 * c) for c in np.clip(obj.meshColor[:3], 0.15, 1.0))
            handle = server.scene.add_mesh_simple(f"{root}/{k}_{obj.name}", mesh.vertices.astype(np.float32),
                                                  mesh.faces.astype(np.uint32), color=rgb, cast_shadow=False,
                                                  receive_shadow=False)
            self.geoms.append((obj.parentJoint, obj.placement.copy()))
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
