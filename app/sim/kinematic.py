"""Kinematic simulation that conserves momentum over each integrated step, not only at the QP solution.

The joints move by the commanded joint velocities. The base displacement `delta_b` is solved from

    A(q_mid) difference(q_k, q_k+1) = 0,   q_mid = interpolate(q_k, q_k+1, 1/2)

on the joint path, iterating the midpoint (a fixed point, converging in a few iterations): the midpoint rule,
second-order accurate (tested against a finely sub-stepped integration of the same joint path). Stepping the
QP's base velocity with Euler instead drifts ~1.4 deg over a 90 deg turn and moves the CoM by millimetres.

`KinematicSimulation` is the readable reference; `CompiledKinematicSimulation` runs the same iteration in C++
(app/sim/kinematic.cpp, module `app.sim._sim_core`), equal to ~1e-12 (tests/test_sim_core.py).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.model.compiled import compiled_module
from app.model.momentum import base_velocity_from_momentum
from app.model.robot_model import RobotModel

CORES = ("compiled", "python")


def sim_core():
    return compiled_module("app.sim._sim_core", "the compiled simulation core")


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


class CompiledKinematicSimulation(KinematicSimulation):
    """`KinematicSimulation` with the base solve, the integrated momentum and the CoM in C++: one call each,
    writing into arrays allocated here (small `np.empty`, not a matrix made by the binding)."""

    def __init__(self, robot: RobotModel, max_iterations: int = 30, tol: float = 1e-14):
        super().__init__(robot, max_iterations, tol)
        self._core = sim_core().KinematicSimulation(robot.model.saveToString(), max_iterations, tol)
        self.iterations = 0  # of the last step's fixed point

    def step(self, q: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        q_next, v_real = np.empty(self.model.nq), np.empty(self.model.nv)
        self.iterations = self._core.step(q, v, dt, q_next, v_real)
        return q_next, v_real

    def integrated_momentum(self, q: np.ndarray, q_next: np.ndarray, dt: float) -> np.ndarray:
        h = np.empty(6)
        self._core.integrated_momentum(q, q_next, dt, h)
        return h

    def com(self, q: np.ndarray) -> np.ndarray:
        c = np.empty(3)
        self._core.com(q, c)
        return c


def make_kinematic_simulation(robot: RobotModel, core: str = "compiled") -> KinematicSimulation:
    return CompiledKinematicSimulation(robot) if core == "compiled" else KinematicSimulation(robot)
