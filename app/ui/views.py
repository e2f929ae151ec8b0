"""Views the robot can take: what its head camera sees of the board after the whole robot turns rigidly about its
centre of mass.

With no external force the centre of mass stays where it is, so a robot that turns its base (with gaits if need
be) and brings its joints back to where they are now has turned rigidly about it. The board seen from the camera
after such a rotation `R` is therefore a view the robot can take, and the servoing can reach it; a pattern that is
no such view (one point dragged alone, a scaled pattern) it can only approach. Dragging the pattern on the camera
view solves for such an `R`; the reachability shown beside the image is the distance (px) from the goal to the
nearest such view.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.config.robot import CameraConfig
from app.model.camera import project_points

EPS = 1e-6  # rad: the step of the numerical derivatives


def turned_camera(oMc: pin.SE3, com: np.ndarray, R: np.ndarray) -> pin.SE3:
    """The camera frame after the whole robot turns by `R` (world) about its centre of mass `com`."""
    return pin.SE3(R @ oMc.rotation, com + R @ (oMc.translation - com))


def view_px(oMc: pin.SE3, com: np.ndarray, R: np.ndarray, corners: np.ndarray, camera: CameraConfig) -> np.ndarray:
    """The board's corners (N x 2 pixels) as the camera sees them after that turn."""
    return camera.to_pixels(project_points(turned_camera(oMc, com, R), corners, camera).s)


def _solve(residual, n: int, iters: int) -> np.ndarray:
    """Gauss-Newton on `n` rotation parameters from zero, with numerical derivatives."""
    x = np.zeros(n)
    for _ in range(iters):
        r = residual(x)
        J = np.column_stack([(residual(x + EPS * e) - r) / EPS for e in np.eye(n)])
        dx = np.linalg.lstsq(J, -r, rcond=None)[0]
        x = x + dx
        if np.max(np.abs(dx)) < 1e-10:
            break
    return x


def nearest_view(oMc: pin.SE3, com: np.ndarray, corners: np.ndarray, camera: CameraConfig, goal_px: np.ndarray,
                 iters: int = 12) -> tuple[np.ndarray, float]:
    """The turn `R` whose view is closest to `goal_px` (N x 2), and the RMS distance (px) left from it."""

    def residual(w):
        return (view_px(oMc, com, pin.exp3(w), corners, camera) - goal_px).ravel()

    w = _solve(residual, 3, iters)
    return pin.exp3(w), float(np.sqrt(np.mean(np.sum(residual(w).reshape(-1, 2) ** 2, axis=1))))


def panned_view(oMc: pin.SE3, com: np.ndarray, corners: np.ndarray, camera: CameraConfig, R_ref: np.ndarray,
                k: int, uv_target: np.ndarray, iters: int = 8) -> np.ndarray:
    """The turn from `R_ref` about the camera's own x and y axes (a pan and a tilt) that brings corner `k` to
    `uv_target` (px): a drag of the whole pattern that stays a view the robot can take."""
    axes = (R_ref @ oMc.rotation)[:, :2]

    def residual(ab):
        return view_px(oMc, com, pin.exp3(axes @ ab) @ R_ref, corners, camera)[k] - uv_target

    return pin.exp3(axes @ _solve(residual, 2, iters)) @ R_ref


def rolled_view(oMc: pin.SE3, R_ref: np.ndarray, angle: float) -> np.ndarray:
    """The turn from `R_ref` about the optical axis that turns the image by `angle` (rad, image axes: x right, y
    down); the camera turns the other way."""
    axis = (R_ref @ oMc.rotation)[:, 2]
    return pin.exp3(-angle * axis) @ R_ref
