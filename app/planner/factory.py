"""The planner a scenario names, around the controller the rig built: the one place that wires them."""

from __future__ import annotations

from app.config.controller import PlannerSettings
from app.control.reorient import ReorientingController
from app.model.capsules import CapsuleSet


def with_planner(controller, robot, all_pairs: CapsuleSet | None, planner: str, settings: PlannerSettings,
                 d_s: float, plans=None):
    """`controller` (the stroke planner over a core, or another controller) as `planner` names it: "strokes" as it
    is, "none" the one-shot task alone, "mpc" tracking plans over every pair of `all_pairs` with the strokes to
    fall back on. `plans(robot, settings, d_s)` makes the plan source (a live session's planner process, or the
    plans a recording kept); None solves them in the step (headless: deterministic). Controllers without strokes
    (PlaCo) are returned as they are."""
    if planner == "strokes" or not isinstance(controller, ReorientingController):
        return controller
    if planner == "none":
        return ReorientingController(controller.core)
    if planner != "mpc":
        raise ValueError(f"unknown planner {planner!r}")
    from app.planner.closed_loop import InProcessPlans, PlanningController

    if plans is not None:
        source = plans(robot, settings, d_s)
    else:
        from app.planner.planner import Planner

        source = InProcessPlans(Planner(robot, all_pairs, settings, d_s=d_s))
    return PlanningController(controller, source, settings)


def planner_process(robot, settings: PlannerSettings, d_s: float):
    """A live session's plan source: the planner in a process of its own beside the loop."""
    from app.planner.process import PlannerProcess

    return PlannerProcess(robot.config.name, settings, d_s)
