"""Pinhole projection of world points into the head camera (normalized coordinates, true depth)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.config.robot import CameraConfig


@dataclass
class FeatureMeasurement:
    """Image point features: `s` (N x 2, x = X/Z, y = Y/Z), depths `Z` (N, m), and per-point visibility.

    A point is visible when it is in front of the camera and inside the image with `margin_px`.
    """

    s: np.ndarray
    Z: np.ndarray
    visible: np.ndarray

    @property
    def all_visible(self) -> bool:
        return bool(np.all(self.visible))


def project_points(
    oMc: pin.SE3, points_world: np.ndarray, camera: CameraConfig, margin_px: float = 0.0, min_depth: float = 0.05
) -> FeatureMeasurement:
    """Project world points (N x 3) through the optical frame `oMc` (z forward, x right, y down)."""
    p_c = (points_world - oMc.translation) @ oMc.rotation  # R^T (p - t), row-wise
    Z = p_c[:, 2]
    in_front = min_depth < Z
    s = p_c[:, :2] / np.where(in_front, Z, 1.0)[:, None]
    return FeatureMeasurement(s=s, Z=Z, visible=in_front & camera.in_image(s, margin_px))
