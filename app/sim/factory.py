"""What a scenario asks for: which simulation steps the robot, and where the image features come from."""

from __future__ import annotations

import numpy as np

from app.config.scenario import Scenario
from app.model.camera import FeatureMeasurement
from app.model.robot_model import RobotModel
from app.sim.kinematic import make_kinematic_simulation
from app.sim.world import BoardWorld


def make_simulation(kind: str, robot: RobotModel, physics_dt: float = 1e-3, core: str = "compiled"):
    """`core`: the kinematic simulation's base solve in C++ ("compiled") or its Python reference ("python"), also
    for the dynamic simulation's kinematic prediction."""
    if kind == "dynamic":
        from app.sim.dynamic import DynamicSimulation

        return DynamicSimulation(robot, physics_dt, core)
    return make_kinematic_simulation(robot, core)


class ProjectedFeatures:
    """The board's corners projected through the camera model: exact, at every control step."""

    image = None
    message = ""
    frames = 0

    def __init__(self, world: BoardWorld):
        self.world = world

    def reset(self) -> None:
        pass

    def measure(self, q: np.ndarray, t: float) -> FeatureMeasurement:
        return self.world.features(q)

    def close(self) -> None:
        pass


def make_feature_source(kind: str, robot: RobotModel, world: BoardWorld, scenario: Scenario):
    if kind == "rendered":
        from app.sim.camera_render import RenderedFeatures

        return RenderedFeatures(robot, world, scenario.board.marker_radius, scenario.camera_hz, scenario.occlusions)
    return ProjectedFeatures(world)
