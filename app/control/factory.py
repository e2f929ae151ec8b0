"""Builds a controller by name, so runners and the UI never import a controller class directly."""

from __future__ import annotations

from app.config.controller import CONTROLLERS, ControllerSettings
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel


def make_core(robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings, mode: str):
    """The one-shot controller `settings.core` names (`ControlCore`): the compiled one, or the Python reference."""
    if settings.core == "python":
        from app.control.controller import HierarchicalController

        return HierarchicalController(robot, capsules, settings, mode)
    from app.control.compiled import CompiledController

    return CompiledController(robot, capsules, settings, mode)


def make_controller(name: str, robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings, mode: str):
    """`hierarchy`: the stroke planner (`ReorientingController`) over the core `settings.core` names."""
    if name == "hierarchy":
        from app.control.reorient import ReorientingController
        from app.gaits.library import load_library

        gaits = load_library(robot)
        return ReorientingController(make_core(robot, capsules, settings, mode), gaits=gaits)
    if name == "placo":
        from app.control.placo_baseline import PlacoBaselineController

        return PlacoBaselineController(robot, capsules, settings, mode)
    raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
