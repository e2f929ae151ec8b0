"""The world around the robot: the target board of visual servoing, fixed in the world."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.config.errors import ConfigError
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


def check_features_in_image(s: np.ndarray, camera: CameraConfig, margin_px: float, key: str, source=None) -> None:
    inside = camera.in_image(s, margin_px)
    if not np.all(inside):
        uv = camera.to_pixels(s)[int(np.argmin(inside))]
        raise ConfigError(
            key,
            f"feature at ({uv[0]:.1f}, {uv[1]:.1f}) px is outside the {camera.width_px} x {camera.height_px} image "
            f"with a {margin_px:g} px margin",
            source,
        )
