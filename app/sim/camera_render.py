"""The head camera as a sensor: MuJoCo renders what it sees, the marker detector turns that into features.

The camera runs at its own rate (`camera_hz`, 15 by default): a frame is taken when the control step reaches the
next frame time, and its features are held until the next one, as a real camera's would be. Rendering is
offscreen on the CPU (EGL with llvmpipe, or OSMesa): no display and no GPU.
"""

from __future__ import annotations

import mujoco
import numpy as np

from app.config.scenario import Occlusion
from app.model.camera import FeatureMeasurement
from app.model.robot_model import RobotModel
from app.sim.mujoco_model import (
    HEAD_CAMERA,
    OCCLUDER,
    BoardScene,
    MujocoState,
    build_model,
    occluder_in_front_of,
    parked_occluder,
)
from app.sim.world import BoardWorld
from app.vision.markers import MarkerDetection, detect_markers


class HeadCameraRenderer:
    """Renders the head camera's view (RGB and metric depth) of the robot and its board at a configuration `q`."""

    def __init__(self, robot: RobotModel, world: BoardWorld, marker_radius: float):
        self.robot = robot
        self.board = BoardScene(world.corners, world.oMc0.rotation, marker_radius, plate_margin=2.0 * marker_radius)
        self.model = build_model(robot, board=self.board)
        self.data = mujoco.MjData(self.model)
        self.state = MujocoState(robot, self.model)
        cam = robot.camera
        self._renderer = mujoco.Renderer(self.model, cam.height_px, cam.width_px)
        self._occluder = self.model.body(OCCLUDER).mocapid[0]
        self._zero_v = np.zeros(robot.nv)
        self.occluded: int | None = None

    def occlude(self, marker: int | None) -> None:
        self.occluded = marker
        pos = parked_occluder(self.board) if marker is None else occluder_in_front_of(self.board, marker)
        self.data.mocap_pos[self._occluder] = pos

    def render(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        self.state.to_mujoco(q, self._zero_v, d.qpos, d.qvel)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        r = self._renderer
        r.update_scene(d, camera=HEAD_CAMERA)
        rgb = r.render()
        r.enable_depth_rendering()
        r.update_scene(d, camera=HEAD_CAMERA)
        depth = r.render()
        r.disable_depth_rendering()
        return rgb, depth

    def close(self) -> None:
        self._renderer.close()


class RenderedFeatures:
    """Features measured on rendered frames at `camera_hz`, held between frames; occlusions on a schedule."""

    def __init__(self, robot: RobotModel, world: BoardWorld, marker_radius: float, camera_hz: float = 15.0,
                 occlusions: tuple[Occlusion, ...] = ()):
        self.renderer = HeadCameraRenderer(robot, world, marker_radius)
        self.camera = robot.camera
        self.period = 1.0 / camera_hz
        self.occlusions = occlusions
        self.reset()

    def reset(self) -> None:
        self._next_frame = 0.0
        self.frames = 0
        self.image: np.ndarray | None = None
        self.detection: MarkerDetection | None = None

    def measure(self, q: np.ndarray, t: float) -> FeatureMeasurement:
        """The features at time `t`: a new frame if one is due, else the last frame's."""
        if self.detection is None or t >= self._next_frame - 1e-9:
            self.renderer.occlude(self._occluded_at(t))
            rgb, depth = self.renderer.render(q)
            self.image = rgb
            self.detection = detect_markers(rgb, depth, self.camera)
            self.frames += 1
            self._next_frame = self.period * (np.floor(t / self.period + 1e-9) + 1.0)
        return self.detection.features

    def _occluded_at(self, t: float) -> int | None:
        for o in self.occlusions:
            if o.from_s - 1e-9 <= t < o.to_s - 1e-9:
                return o.marker
        return None

    @property
    def message(self) -> str:
        return "" if self.detection is None else self.detection.message

    def close(self) -> None:
        self.renderer.close()
