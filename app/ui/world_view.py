"""The scene every view shares (the live app, the browser replay, the exported 3D replay): the world around the
robot, where the viewer starts, and where the head camera's feature panel hangs."""

from __future__ import annotations

import socket
from collections.abc import Callable

import numpy as np
import viser

from app.config.robot import CameraConfig
from app.ui.camera_view import CameraLayer

VIEWER_POSITION = np.array([2.0, -2.1, 1.1])
VIEWER_LOOK_AT = (0.0, 0.3, 0.1)
PANEL_POSITION = np.array([0.1, 1.25, 0.45])


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def facing(position: np.ndarray, viewer: np.ndarray) -> np.ndarray:
    """Rotation of an image panel at `position` seen upright from `viewer` (OpenCV axes: x right, y down)."""
    z = position - viewer
    z /= np.linalg.norm(z)
    y = np.array([0.0, 0.0, -1.0]) - z * (-z[2])
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def add_world(server: viser.ViserServer, board_corners: np.ndarray | None = None):
    """Up axis, floor grid and, if given, the target board (returned, to move it when a scenario changes it)."""
    scene = server.scene
    scene.set_up_direction("+z")
    scene.add_grid("/grid", width=6.0, height=6.0, position=(0.0, 0.0, -1.2), cell_color=(200, 200, 210))
    if board_corners is None:
        return None
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
    board = scene.add_mesh_simple("/board", board_corners.astype(np.float32), faces, color=(235, 235, 225),
                                  side="double", cast_shadow=False, receive_shadow=False)
    scene.add_label("/board_label", "target board", position=board_corners[0])
    return board


def add_goal_frame(server: viser.ViserServer):
    return server.scene.add_frame("/goal", axes_length=0.35, axes_radius=0.008, origin_radius=0.02)


def add_feature_panel(server: viser.ViserServer, camera: CameraConfig,
                      on_goal: Callable[[int, np.ndarray, str], bool], **kwargs) -> CameraLayer:
    return CameraLayer(server, camera, PANEL_POSITION, facing(PANEL_POSITION, VIEWER_POSITION), on_goal, **kwargs)


def place_viewer(client: viser.ClientHandle) -> None:
    client.camera.position = VIEWER_POSITION
    client.camera.look_at = VIEWER_LOOK_AT
