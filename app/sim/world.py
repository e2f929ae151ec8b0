"""The world around the robot: the target board of visual servoing, fixed in the world."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.config.robot import CameraConfig
from app.model.camera import project_points


def board_corners(oMc: pin.SE3, distance: float, size: float) -> np.ndarray:
    """4 corners (4 x 3, world) of a square board facing the camera `oMc`, centred on its optical axis.

    Order: top-left, top-right, bottom-right, bottom-left as seen in the image (x right, y down).
    """
    h = 0.5 * size
    local = np.array([[-h, -h, distance], [h, -h, distance], [h, h, distance], [-h, h, distance]])
    return local @ oMc.rotation.T + oMc.translation


def desired_features_from_rotation(
    oMc: pin.SE3, corners: np.ndarray, rpy: np.ndarray, camera: CameraConfig
) -> np.ndarray:
    """The board as seen from the camera `oMc` turned about its own axes by `rpyToMatrix(rpy)`."""
    turned = pin.SE3(oMc.rotation @ pin.rpy.rpyToMatrix(*rpy), oMc.translation)
    return project_points(turned, corners, camera).s


def desired_features_from_body_turn(oMc: pin.SE3, com: np.ndarray, corners: np.ndarray, angle: float,
                                    camera: CameraConfig) -> np.ndarray:
    """The board as seen once the whole robot, rigid, turns by `angle` about the line from its centre of mass `com`
    to the board's centre: a camera pose momentum conservation allows (the CoM stays), which only loops reach."""
    axis = corners.mean(axis=0) - com
    R = pin.exp3(angle * axis / np.linalg.norm(axis))
    turned = pin.SE3(R @ oMc.rotation, com + R @ (oMc.translation - com))
    return project_points(turned, corners, camera).s


class BoardWorld:
    """The world of a session: the board, fixed where the head camera sees it at `q0`, and what the camera
    measures of it at any `q`."""

    def __init__(self, robot, distance_m: float, size_m: float, q0: np.ndarray):
        self.robot = robot
        self._data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, self._data, q0)
        self.oMc0 = self._data.oMf[robot.camera_frame_id].copy()
        self.R0 = self._data.oMi[1].rotation.copy()
        self.com0 = pin.centerOfMass(robot.model, self._data, q0).copy()
        self.corners = board_corners(self.oMc0, distance_m, size_m)

    def camera_pose(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self.robot.model, self._data, q)
        return self._data.oMf[self.robot.camera_frame_id].copy()

    def features(self, q: np.ndarray, margin_px: float = 0.0):
        return project_points(self.camera_pose(q), self.corners, self.robot.camera, margin_px)
