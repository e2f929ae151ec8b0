"""The compiled model (app.planner._planner_core, reduced.hpp): the same knots as model.py, solved in C++ by BoxFDDP
in one call per solve (the GIL released), from the parameters made here in one place."""

from __future__ import annotations

import numpy as np
import pinocchio as pin  # noqa: F401  (first: it loads the Pinocchio libraries crocoddyl's library links)

from app.config.controller import PlannerSettings
from app.model.capsules import CapsuleSet, capsule_arrays
from app.planner.kinematics import Bounds


def load_planner_core():
    from app.planner import _planner_core

    return _planner_core


def compiled_parameters(robot, capsules: CapsuleSet, planned: np.ndarray, bounds: Bounds,
                        settings: PlannerSettings) -> dict:
    """Everything the compiled planner is made with: the robot's model as text and the held joints, the capsules,
    the planned joints, their limits and the cost weights (the module's WEIGHTS)."""
    core = load_planner_core()
    return {
        "robot": {"model": robot.model.saveToString(), "q_joints": np.ascontiguousarray(robot.q_d[7:], dtype=float)},
        "capsules": capsule_arrays(capsules),
        "planned": np.ascontiguousarray(planned, dtype=np.int64),
        "bounds": {"q_lower": bounds.q_lower, "q_upper": bounds.q_upper, "v_limit": bounds.v_limit,
                   "a_limit": bounds.a_limit, "theta_d": bounds.theta_d, "d_min": float(bounds.d_min)},
        "weights": {k: float(getattr(settings, k)) for k in core.WEIGHTS},
        "knots": settings.knots,
        "knot_dt": float(settings.knot_dt),
    }


def make_compiled(robot, capsules: CapsuleSet, planned: np.ndarray, bounds: Bounds, settings: PlannerSettings):
    """The compiled planner (`_planner_core.Planner`)."""
    p = compiled_parameters(robot, capsules, planned, bounds, settings)
    for key in ("q_lower", "q_upper", "v_limit", "a_limit", "theta_d"):
        p["bounds"][key] = np.ascontiguousarray(p["bounds"][key], dtype=float)
    return load_planner_core().Planner(**p)
