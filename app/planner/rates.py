"""How fast the base can turn about each body axis: two rates (issue 20, point 6).

- The instantaneous upper bound: at `q_d`, every joint at `v_max` with the sign that turns the base most about the
  axis. `omega = -[A_b^-1 A_j]_angular w` is linear in `w`, so the best `w` is `v_max sign(c)` with `c` the axis'
  row, and the bound is `sum |c_i| v_max_i`.
- The best closed loop under all the limits: a loop must come back to where it started, so it turns by the
  curvature of the momentum map it encloses, not by the instantaneous rate. The optimised loops of the gait library
  (every limit and capsule pair enforced; `orbit-teleop gaits`) give the rate per body axis; the planner's own rate
  is measured on the single turns (`python -m app.bench.mpc turns`).

    python -m app.bench.mpc rates
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin

from app.gaits.library import load_library
from app.gaits.loop import AXES
from app.model.robot_model import RobotModel


def instantaneous_bound(robot, q: np.ndarray | None = None) -> np.ndarray:
    """Per body axis (rad/s): the largest base angular speed any joint velocity within `v_max` gives at `q`."""
    q = robot.q_d if q is None else q
    Ag = pin.computeCentroidalMap(robot.model, robot.model.createData(), q)
    C = -np.linalg.solve(Ag[:, :6], Ag[:, 6:])[3:]
    v = np.where(np.isfinite(robot.limits.v_max), robot.limits.v_max, 0.0)
    return np.abs(C) @ v


def loop_rates(robot) -> dict[str, float]:
    """The gait library's optimised loops: rotation per cycle over the period, rad/s, by gait name."""
    return {g.name: float(g.rotation[g.axis] / g.period) for g in load_library(robot)}


def main(robots: tuple[str, ...] = ("g1", "talos")) -> int:
    out = {}
    for name in robots:
        robot = RobotModel.load(name)
        bound = instantaneous_bound(robot)
        out[name] = {"instantaneous_bound_deg_s": {AXES[i]: float(np.degrees(bound[i])) for i in range(3)},
                     "optimised_loop_deg_s": {k: float(np.degrees(v)) for k, v in loop_rates(robot).items()}}
    print(json.dumps(out, indent=1))
    return 0
