"""The paper's controller: a strict two-level hierarchy under hard momentum, collision and limit constraints.

It owns, explicitly, the only state carried between steps: the previous command `v_prev` (for the acceleration
limits), the previous capsule distances (for the dampers' approach speeds), the mode and the targets; and, for
display only, the last step's solution (`active_constraints`). Everything else is recomputed from `q` and the
measured features each step. The tasks (`tasks/`) give `TaskRows`; the constraints (`constraints/`) give one
`ConstraintRows` each, and the hierarchy takes their list. `app.control.compiled.CompiledController` is its C++
twin (`controller.hpp`, `HierarchicalController`); both implement `app.control.protocol.ControlCore`.
"""

from __future__ import annotations

import time

import numpy as np

from app.config.controller import ControllerSettings, check_mode
from app.config.errors import Refusal
from app.control import checks
from app.control.constraints import acceleration_limits, self_collision
from app.control.constraints.acceleration_limits import AccelerationLimitConstraint
from app.control.constraints.joint_limits import JointLimitConstraint
from app.control.constraints.momentum import MomentumConstraint
from app.control.constraints.self_collision import SelfCollisionConstraint
from app.control.hierarchy import StrictHierarchy
from app.control.kinematics import KinematicState
from app.control.qp import make_backend
from app.control.tasks.base_orientation import BaseOrientationTask
from app.control.tasks.posture import HoldTask, PostureTask
from app.control.tasks.stroke import StrokeTask
from app.control.tasks.visual_servoing import VisualServoingTask
from app.control.types import StepResult
from app.model.camera import FeatureMeasurement
from app.model.capsules import CapsuleSet
from app.model.momentum import base_velocity_from_momentum
from app.model.robot_model import RobotModel

_ACTIVE_TOL = 1e-7
# The relaxations of this controller's constraints, in the order the hierarchy takes them (the core's RELAXATIONS).
RELAXATION_ORDER = (self_collision.RELAXATION, acceleration_limits.RELAXATION)


class HierarchicalController:
    def __init__(
        self,
        robot: RobotModel,
        capsules: CapsuleSet,
        settings: ControllerSettings,
        mode: str = "base_orientation",
    ):
        self.robot = robot
        self.capsules = capsules
        self.settings = settings
        self.mode = check_mode(mode)
        nv = robot.nv
        self.state = KinematicState(robot)
        self.orientation = BaseOrientationTask(nv, settings.k_orientation)
        self.visual = VisualServoingTask(settings.lambda_)
        self.posture = PostureTask(nv, robot.q_d, settings.k_posture)
        self.hold = HoldTask(nv)
        self.stroke = StrokeTask(nv)
        self.stroking = False  # level 1 is `stroke` (set by a reorientation), whatever the mode
        self.momentum = MomentumConstraint()
        self.collision = SelfCollisionConstraint(
            capsules, settings.d_s, settings.d_activation, settings.xi, robot.limits.a_max, settings.dt,
            settings.brake_fraction,
        )
        self.limits = JointLimitConstraint(robot.limits, nv, settings.dt, settings.xi)
        self.acceleration = AccelerationLimitConstraint(robot.limits, nv, settings.dt)
        self.hierarchy = StrictHierarchy(nv, make_backend(settings.solver), eps1=settings.eps_primary)
        self.v_prev = np.zeros(nv)
        self._d_prev: np.ndarray | None = None  # capsule pair distances at the previous step
        self._last = None  # the last step's solution and bounds, for `active_constraints`

    # --- commands: each validates its input, so a bad value is refused and the last valid target kept -------
    def reset(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        """At rest, targets seeded from the current state: nothing moves until a target changes."""
        self.v_prev = np.zeros(self.robot.nv)
        self._d_prev = None
        self._last = None
        self.seed_targets(q, features)

    def seed_targets(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        self.state.update(self._checked_q(q))
        self.orientation.R_des = self.state.R_base.copy()
        if features is not None:
            self.visual.s_d = features.s.copy()

    def set_mode(self, mode: str, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        self.mode = check_mode(mode, Refusal)
        self.seed_targets(q, features)

    def set_orientation_target(self, R_des: np.ndarray) -> None:
        self.orientation.R_des = checks.checked_rotation(R_des).copy()

    def set_feature_target(self, s_d: np.ndarray, s_dot_d: np.ndarray | None = None) -> None:
        s_d, s_dot_d = checks.checked_feature_target(s_d, s_dot_d, self.visual.s_d)
        self.visual.s_d = s_d.copy()
        self.visual.s_dot_d = s_dot_d

    def set_gains(self, lambda_: float | None = None, k_posture: float | None = None,
                  k_orientation: float | None = None, d_s: float | None = None) -> None:
        """Live gain changes; all are checked before any is applied."""
        lambda_, k_posture, k_orientation, d_s = checks.checked_gains(lambda_, k_posture, k_orientation, d_s,
                                                                      self.collision.d_activation)
        if lambda_ is not None:
            self.visual.lambda_ = lambda_
        if k_posture is not None:
            self.posture.k_posture = k_posture
        if k_orientation is not None:
            self.orientation.k_orientation = k_orientation
        if d_s is not None:
            self.collision.d_s = d_s

    def _checked_q(self, q: np.ndarray) -> np.ndarray:
        return checks.checked_q(q, self.robot.nq)

    # --- the control step -----------------------------------------------------------------------------------
    def step(self, q: np.ndarray, features: FeatureMeasurement | None = None, hold: bool = False) -> StepResult:
        """One control step at `q`. `hold` replaces the primary task by coming to rest (an operator's Stop),
        under the same constraints."""
        clock = time.perf_counter
        t0 = clock()
        state = self.state
        state.update(checks.checked_q(q, self.robot.nq))
        t1 = clock()
        coll = self.collision.rows(state, self._d_prev)
        self._d_prev = coll.d_all
        t2 = clock()
        momentum = self.momentum.rows(state)
        limits = self.limits.rows(state)
        acceleration = self.acceleration.rows(state, self.v_prev)
        lost = False
        if hold:
            task1 = self.hold.rows(state)
        elif self.stroking:
            task1 = self.stroke.rows(state)
        elif self.mode in ("base_orientation", "reorient"):
            task1 = self.orientation.rows(state)
        elif features is None or not features.all_visible or self.visual.s_d is None:
            hold = lost = True
            task1 = self.hold.rows(state)
        else:
            task1 = self.visual.rows(state, features)
        task2 = None if hold or self.stroking else self.posture.rows(state)
        constraints = [momentum, limits, acceleration, coll]
        t3 = clock()
        res = self.hierarchy.solve(task1, task2, self.settings.eps, constraints, self.v_prev, self.settings.mu,
                                   self.settings.mu_posture)
        t4 = clock()

        if res.failed:
            v = self._decelerate(limits.lb, limits.ub)
            status = "qp_failed"
        else:
            v = res.v
            status = "hold" if hold else ("relaxed" if res.relaxed else "ok")
        self.v_prev = v.copy()
        self._last = (v, res, coll, acceleration.lb.copy(), acceleration.ub.copy())
        error = task1.error
        if (hold or self.stroking) and self.mode in ("base_orientation", "reorient"):
            error = self.orientation.rows(state).error
        elif hold and features is not None and self.visual.s_d is not None:
            error = float(np.linalg.norm(features.s - self.visual.s_d))
        return StepResult(
            v=v,
            status=status,
            task_error=error,
            momentum_residual=float(np.linalg.norm(momentum.A @ v)),
            min_distance=coll.min_distance,
            relaxed=tuple(res.relaxed),
            features_visible=not lost,
            level2_failed=not res.level2_ok and not res.failed,
            timing={"kinematics": t1 - t0, "collision": t2 - t1, "tasks": t3 - t2, "qp": t4 - t3},
        )

    def _decelerate(self, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        """Fallback when no QP could be solved: brake every joint at a_max, base from momentum conservation."""
        lim = self.robot.limits
        v = self.v_prev.copy()
        step = lim.a_max * self.settings.dt
        v[6:] = np.clip(v[6:] - np.clip(v[6:], -step, step), lb[6:], ub[6:])
        v[:6] = base_velocity_from_momentum(self.state.Ag, v[6:])
        return v

    def active_pairs(self) -> list[str]:
        """The capsule pairs that had a damper row at the last step (free: read, not computed)."""
        last = self._last
        return [] if last is None else list(last[2].names)

    def active_constraints(self) -> tuple[str, ...]:
        """Names of the constraints binding at the last step's solution (for a QP status display; computed on
        demand, off the control step's path)."""
        return active_constraint_names(self.robot, self._last)


def active_constraint_names(robot: RobotModel, last) -> tuple[str, ...]:
    """The constraints binding at a step's solution `last` = (v, the hierarchy's result, the damper rows, the
    acceleration bounds): `position:`, `velocity:` or `acceleration:` and the joint, `collision:` and the pair."""
    if last is None or last[1].failed:
        return ()
    v, res, coll, lb_acc, ub_acc = last
    names = []
    joints = robot.joint_names
    lim = robot.limits
    at_ub = np.flatnonzero(v[6:] >= res.ub - _ACTIVE_TOL)
    at_lb = np.flatnonzero(v[6:] <= res.lb + _ACTIVE_TOL)
    for i in np.concatenate([at_ub, at_lb]):
        bound = res.ub[i] if i in at_ub else res.lb[i]
        if abs(abs(bound) - lim.v_max[i]) <= _ACTIVE_TOL:
            kind = "velocity"
        elif abs(bound - (ub_acc[6 + i] if i in at_ub else lb_acc[6 + i])) <= _ACTIVE_TOL:
            kind = "acceleration"
        else:
            kind = "position"
        names.append(f"{kind}:{joints[i]}")
    if len(coll.names):
        binding = np.flatnonzero(coll.G @ v >= res.h - _ACTIVE_TOL)
        names.extend(f"collision:{coll.names[k]}" for k in binding)
    return tuple(names)
