"""Per-step records of a run and the summary figures computed from them.

`RunBookkeeping` is what the runner reads at every configuration a run passes through (net turn, CoM drift, the
smallest distance over every non-adjacent capsule pair, the orientation error): the readable reference, in
Python; `CompiledRunBookkeeping` does the same in one C++ call per step (app/runner/metrics.cpp, coal capsules, module
`app.runner._metrics_core`), equal to 1e-9 m (tests/test_sim_core.py).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.model.attitude import base_rotation
from app.model.capsules import CapsuleSet, capsule_arrays
from app.model.compiled import compiled_module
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


class RunBookkeeping:
    """Over a run from `q_0`: the net turn `sum_k log3(R_k^T R_k+1)`, the CoM drift `max_k |c(q_k) - c(q_0)|`,
    and `min_k min_pairs d(q_k)` over the capsule pairs of `pairs` (exact segment distances, minus the radii)."""

    def __init__(self, robot: RobotModel, pairs: CapsuleSet):
        self.model, self.data, self.pairs = robot.model, robot.model.createData(), pairs
        self.reset(robot.q_d)

    def reset(self, q0: np.ndarray) -> None:
        self.com0 = pin.centerOfMass(self.model, self.data, q0).copy()  # fills oMi at q0 too
        self.turn = np.zeros(3)
        self.com_drift = 0.0
        self.min_all_pairs = self._min_distance_placed()

    def min_distance(self, q: np.ndarray) -> float:
        """The smallest distance over the pairs at `q`."""
        pin.forwardKinematics(self.model, self.data, q)
        return self._min_distance_placed()

    def _min_distance_placed(self) -> float:
        a, b = self.pairs.world_segments(self.data)
        return float(self.pairs.distances(a, b).d.min())

    def step(self, q: np.ndarray, q_next: np.ndarray) -> None:
        """After the step `q -> q_next`."""
        self.turn = self.turn + pin.log3(base_rotation(q).T @ base_rotation(q_next))
        c = pin.centerOfMass(self.model, self.data, q_next)
        self.com_drift = max(self.com_drift, float(np.linalg.norm(c - self.com0)))
        self.min_all_pairs = min(self.min_all_pairs, self._min_distance_placed())


def metrics_core():
    return compiled_module("app.runner._metrics_core", "the compiled bookkeeping")


class CompiledRunBookkeeping:
    """`RunBookkeeping` in C++: the same figures, one call per step."""

    def __init__(self, robot: RobotModel, pairs: CapsuleSet):
        self._core = metrics_core().RunBookkeeping(robot.model.saveToString(), capsule_arrays(pairs))
        self.step = self._core.step
        self.min_distance = self._core.min_distance
        self.reset = self._core.reset
        self.reset(robot.q_d)

    @property
    def turn(self) -> np.ndarray:
        return self._core.turn

    @property
    def com_drift(self) -> float:
        return self._core.com_drift

    @property
    def min_all_pairs(self) -> float:
        return self._core.min_all_pairs


def make_bookkeeping(robot: RobotModel, pairs: CapsuleSet, core: str = "compiled"):
    return CompiledRunBookkeeping(robot, pairs) if core == "compiled" else RunBookkeeping(robot, pairs)
