"""Per-step records of a run and the summary figures computed from them."""

from __future__ import annotations

import numpy as np

from app.model.robot_model import RobotModel

LIMIT_TOL = 1e-6
REVERSAL_MIN_SPEED = 1e-3


def reversal_steps(v_joint: np.ndarray) -> np.ndarray:
    """Steps at which one joint's velocity changes sign, between values above `REVERSAL_MIN_SPEED` in magnitude
    (a zero crossing of a slow joint is not a reversal; slow samples in between do not hide one)."""
    strong = np.flatnonzero(np.abs(v_joint) > REVERSAL_MIN_SPEED)
    return strong[1:][np.diff(np.sign(v_joint[strong])) != 0]


def velocity_reversals_per_s(v_joints: np.ndarray, dt: float) -> float:
    """Largest over joints of the sign changes per second of the joint velocity over the whole run."""
    if len(v_joints) < 2:
        return 0.0
    worst = max(len(reversal_steps(column)) for column in v_joints.T)
    return worst / (len(v_joints) * dt)


def max_reversals_in_window(v_joints: np.ndarray, dt: float, window_s: float = 1.0) -> int:
    """Largest over joints and over sliding windows of `window_s` of the number of reversals: a burst of
    chatter that the whole-run rate averages away."""
    width = max(1, round(window_s / dt))
    worst = 0
    for column in v_joints.T:
        steps = reversal_steps(column)
        if len(steps):
            worst = max(worst, int(np.max(np.searchsorted(steps, steps + width) - np.arange(len(steps)))))
    return worst


def limit_violations(robot: RobotModel, q: np.ndarray, v: np.ndarray, dt: float) -> dict[str, int]:
    """Counts of (step, joint) samples beyond each limit, with a 1e-6 tolerance (on |dv| for accelerations).

    The first sample's acceleration is counted from rest.
    """
    lim = robot.limits
    qj, vj = q[:, 7:], v[:, 6:]
    acc = np.diff(np.vstack([np.zeros((1, vj.shape[1])), vj]), axis=0) / dt
    outside = (qj < lim.q_lower - LIMIT_TOL) | (qj > lim.q_upper + LIMIT_TOL)
    return {
        "joint_limit_violations": int(np.count_nonzero(outside)),
        "velocity_limit_violations": int(np.count_nonzero(np.abs(vj) > lim.v_max + LIMIT_TOL)),
        "acceleration_limit_violations": int(np.count_nonzero(np.abs(acc) > lim.a_max + LIMIT_TOL / dt)),
    }


def limit_excess(robot: RobotModel, q: np.ndarray, v: np.ndarray, dt: float) -> dict[str, float]:
    """How far a measured trajectory goes beyond each limit (<= 0: within), for the dynamic simulation, where
    the servos track the commanded motion with a small lag. Positions against the limits with their margin."""
    lim = robot.limits
    qj, vj = q[:, 7:], v[:, 6:]
    acc = np.diff(vj, axis=0) / dt
    return {
        "measured_joint_limit_excess_rad": float(np.max(np.maximum(qj - lim.q_upper, lim.q_lower - qj))),
        "measured_velocity_limit_excess": float(np.max(np.abs(vj) - lim.v_max)),
        "measured_acceleration_limit_excess": float(np.max(np.abs(acc) - lim.a_max, initial=-np.inf)),
    }
