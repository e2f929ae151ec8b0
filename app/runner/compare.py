"""Kinematic against dynamic: replay a kinematic run's commanded joint motion open loop through MuJoCo's servos.

The kinematic model claims that moving the joints along a path turns the base by a definite amount (momentum
conservation). Physics, with real inertias, actuators and an integrator, is the check: `kinematic_dynamic_gap_deg`
is the angle between the two base orientations at the end.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from app.model.robot_model import RobotModel
from app.sim.dynamic import DynamicSimulation


def compare_dynamics(robot: RobotModel, q: np.ndarray, v: np.ndarray, dt: float, physics_dt: float = 1e-3,
                     core: str = "compiled") -> dict:
    """`q`, `v`: a kinematic run's states (T x nq, T x nv; `v[k + 1]` the command of step k); `core`: the run's,
    for the dynamic simulation's kinematic prediction."""
    sim = DynamicSimulation(robot, physics_dt, core)
    sim.reset(q[0])
    h0 = sim.momentum()
    drift = np.zeros(2)
    gap = np.zeros(len(q))
    q_dyn = sim.q
    t0 = time.perf_counter()
    for k in range(len(q) - 1):
        q_dyn, _ = sim.step(q_dyn, v[k + 1], dt)
        h = sim.momentum() - h0
        drift = np.maximum(drift, [np.linalg.norm(h[:3]), np.linalg.norm(h[3:])])
        gap[k + 1] = _angle(q_dyn, q[k + 1])
    seconds = time.perf_counter() - t0
    return {
        "kinematic_dynamic_gap_deg": float(np.degrees(gap[-1])),
        "max_kinematic_dynamic_gap_deg": float(np.degrees(gap.max())),
        "dynamic_linear_momentum_drift": float(drift[0]),
        "dynamic_angular_momentum_drift": float(drift[1]),
        "dynamic_joint_tracking_error_rad": float(np.max(np.abs(q_dyn[7:] - q[-1][7:]))),
        "dynamic_real_time_factor": float((len(q) - 1) * dt / seconds),
    }


def _angle(q_a: np.ndarray, q_b: np.ndarray) -> float:
    R_a, R_b = pin.Quaternion(q_a[3:7]).matrix(), pin.Quaternion(q_b[3:7]).matrix()
    return float(np.linalg.norm(pin.log3(R_a.T @ R_b)))
