"""Per-step records of a run and the summary figures computed from them."""

from __future__ import annotations

import numpy as np

from app.model.robot_model import RobotModel

LIMIT_TOL = 1e-6
REVERSAL_MIN_SPEED = 1e-3


def velocity_reversals_per_s(v_joints: np.ndarray, dt: float) -> float:
    """Largest over joints of the sign changes per second of the joint velocity, counting only changes between
    values above `REVERSAL_MIN_SPEED` in magnitude (a zero crossing of a slow joint is not a reversal)."""
    if len(v_joints) < 2:
        return 0.0
    worst = 0
    for column in v_joints.T:
        strong = column[np.abs(column) > REVERSAL_MIN_SPEED]
        if len(strong) > 1:
            worst = max(worst, int(np.count_nonzero(np.diff(np.sign(strong)) != 0)))
    return worst / (len(v_joints) * dt)


def limit_violations(robot: RobotModel, q: np.ndarray, v: np.ndarray, dt: float) -> dict[str, int]:
    """Counts of (step, joint) samples beyond each limit, with a 1e-6 tolerance."""
    lim = robot.limits
    qj, vj = q[:, 7:], v[:, 6:]
    acc = np.diff(np.vstack([np.zeros((1, vj.shape[1])), vj]), axis=0) / dt
    outside = (qj < lim.q_lower - LIMIT_TOL) | (qj > lim.q_upper + LIMIT_TOL)
    return {
        "joint_limit_violations": int(np.count_nonzero(outside)),
        "velocity_limit_violations": int(np.count_nonzero(np.abs(vj) > lim.v_max + LIMIT_TOL)),
        "acceleration_limit_violations": int(np.count_nonzero(np.abs(acc) > lim.a_max + LIMIT_TOL / dt)),
    }
