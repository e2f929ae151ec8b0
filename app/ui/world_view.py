"""The scene every view shares (the live app, the browser replay, the exported 3D replay): the world around the
robot, the frames of the goal and of the head camera, and where the viewer starts (and returns to on Reset View)."""

from __future__ import annotations

import socket

import numpy as np
import viser

from app.config.robot import CameraConfig

VIEWER_POSITION = np.array([2.0, -2.1, 1.1])
VIEWER_LOOK_AT = (0.0, 0.3, 0.1)


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def add_world(server: viser.ViserServer, board_corners: np.ndarray | None = None):
    """Up axis, floor grid and, if given, the target board (returned, to move it when a scenario changes it)."""
    scene = server.scene
    scene.set_up_direction("+z")
    # A browser without a GPU renders on the CPU (SwiftShader, 3-5 frames a second at 1400 x 900 with shadows and
    # an environment map): no shadows, no environment map, a smaller grid (each about doubled its frame rate).
    scene.configure_default_lights(cast_shadow=False)
    scene.configure_environment_map(None)
    scene.add_light_hemisphere("/fill_light", sky_color=(255, 255, 255), ground_color=(90, 90, 100), intensity=2.0,
                              position=(0.0, 0.0, 10.0))  # sky along +z
    server.initial_camera.position = VIEWER_POSITION  # viser's Reset View comes back here
    server.initial_camera.look_at = VIEWER_LOOK_AT
    scene.add_grid("/grid", width=4.0, height=4.0, position=(0.0, 0.0, -1.2), cell_color=(200, 200, 210))
    if board_corners is None:
        return None
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
    board = scene.add_mesh_simple("/board", board_corners.astype(np.float32), faces, color=(235, 235, 225),
                                  side="double", cast_shadow=False, receive_shadow=False)
    scene.add_label("/board_label", "target board", position=board_corners[0])
    return board


def add_goal_frame(server: viser.ViserServer, label: bool = True):
    """The target orientation's frame at the base, labelled at the tip of its x axis (clear of the body)."""
    frame = server.scene.add_frame("/goal", axes_length=0.35, axes_radius=0.008, origin_radius=0.02)
    if label:
        server.scene.add_label("/goal/label", "target", position=(0.38, 0.0, 0.0))
    return frame


def add_camera_frustum(server: viser.ViserServer, camera: CameraConfig):
    """Where the head camera looks (its view is each browser's camera panel)."""
    return server.scene.add_camera_frustum("/camera_frustum", fov=camera.vertical_fov,
                                           aspect=camera.width_px / camera.height_px, scale=0.12,
                                           color=(240, 180, 40))


def place_viewer(client: viser.ClientHandle) -> None:
    client.camera.position = VIEWER_POSITION
    client.camera.look_at = VIEWER_LOOK_AT
