"""Builds a controller by name, so runners and the UI never import a controller class directly."""

from __future__ import annotations

from app.config.controller import CONTROLLERS, ControllerSettings
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel


def make_controller(name: str, robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings, mode: str):
    """`hierarchy` steps through the core `settings.core` names: the compiled one, or the Python reference."""
    if name == "hierarchy":
        from app.control.reorient import ReorientingController
        from app.gaits.library import load_library

        gaits = load_library(robot)
        if settings.core == "python":
            return ReorientingController(robot, capsules, settings, mode, gaits=gaits)
        from app.control.compiled import CompiledReorientingController

        return CompiledReorientingController(robot, capsules, settings, mode, gaits=gaits)
    if name == "placo":
        from app.control.placo_baseline import PlacoBaselineController

        return PlacoBaselineController(robot, capsules, settings, mode)
    raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
