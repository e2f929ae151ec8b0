"""Builds a controller by name, so runners and the UI never import a controller class directly."""

from __future__ import annotations

from app.config.controller import CONTROLLERS, ControllerSettings
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel


def make_controller(name: str, robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings, mode: str):
    if name == "hierarchy":
        from app.control.reorient import ReorientingController
        from app.gaits.library import load_library

        return ReorientingController(robot, capsules, settings, mode, gaits=load_library(robot))
    if name == "placo":
        from app.control.placo_baseline import PlacoBaselineController

        return PlacoBaselineController(robot, capsules, settings, mode)
    raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
