"""Kinematic simulation that conserves momentum over each integrated step, not only at the QP solution.

The joints move by the commanded joint velocities. The base displacement `delta_b` is solved from

    A(q_mid) difference(q_k, q_k+1) = 0,   q_mid = interpolate(q_k, q_k+1, 1/2)

on the joint path, iterating the midpoint (a fixed point, converging in a few iterations): the midpoint rule,
second-order accurate (tested against a finely sub-stepped integration of the same joint path). Stepping the
QP's base velocity with Euler instead drifts ~1.4 deg over a 90 deg turn and moves the CoM by millimetres.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.control.kinematics import base_velocity_from_momentum
from app.model.robot_model import RobotModel


class KinematicSimulation:
    def __init__(self, robot: RobotModel, max_iterations: int = 30, tol: float = 1e-14):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.max_iterations = max_iterations
        self.tol = tol

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Nothing to reset: the kinematic simulation carries no state between steps."""

    def step(self, q: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Returns `q_next` and the velocity actually realised, `difference(q, q_next) / dt`."""
        m, d = self.model, self.data
        delta = v * dt
        for _ in range(self.max_iterations):
            q_next = pin.integrate(m, q, delta)
            Ag = pin.computeCentroidalMap(m, d, pin.interpolate(m, q, q_next, 0.5))
            base = base_velocity_from_momentum(Ag, delta[6:])
            change = np.max(np.abs(base - delta[:6]))
            delta[:6] = base
            if change <= self.tol:
                break
        else:
            if change > 1e-9:
                raise RuntimeError(f"momentum-conserving base step did not converge (last change {change:.1e})")
        q_next = pin.integrate(m, q, delta)
        return q_next, delta / dt

    def integrated_momentum(self, q: np.ndarray, q_next: np.ndarray, dt: float) -> np.ndarray:
        """`A(q_mid) difference(q, q_next) / dt`: the momentum the integrated step carries, [linear; angular]."""
        m, d = self.model, self.data
        Ag = pin.computeCentroidalMap(m, d, pin.interpolate(m, q, q_next, 0.5))
        return Ag @ pin.difference(m, q, q_next) / dt

    def com(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.model, self.data, q).copy()
