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
