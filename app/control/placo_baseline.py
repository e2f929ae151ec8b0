"""A baseline controller on PlaCo's `KinematicsSolver`, for comparison with the strict hierarchy.

One weighted QP in joint displacements `dq` per step, with PlaCo's own tasks and constraints:

- hard: zero centroidal angular momentum (`CentroidalMomentumTask`), CoM held where it is (`CoMTask` targeted
  at the current CoM each step, i.e. zero linear momentum, as the hierarchy's `A v = 0`), and the base
  orientation (`OrientationTask`) on a target moved each step to `R exp(k_orientation dt log(R^T R_des))`
  (PlaCo solves for `dq` toward full-error targets, so a gain is imposed by moving the target);
- soft: posture toward `q_d` on a target moved by `k_posture dt (q_d - q)`, plus a regularization
  `eps ||dq||^2` (the hierarchy's level-2 cost, times `dt^2`);
- constraints: joint position and velocity limits (`robot.limits`) and self-collision constraints on the
  CapsuleSet's capsules and pairs, with margin `d_s`.

PlaCo has no strict hierarchy, no acceleration limits and no collision damper. When the hard orientation step is
infeasible (typically the rate `k_orientation |e|` needs more than the joint velocity or position limits allow),
the step is solved again with the orientation task "scaled" (PlaCo's priority that shrinks a task's step until
the hard rows hold): status "relaxed", `relaxed == ("base_orientation",)`. If that fails too the command is
zero, status "qp_failed". PlaCo loads the URDF into its own Pinocchio model; configurations and velocities are
mapped to and from `RobotModel.model` by joint name.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import placo

from app.config.controller import ControllerSettings
from app.control.kinematics import base_velocity_from_momentum
from app.control.types import StepResult
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel

MODE = "base_orientation"
_FINITE_VELOCITY = 1e3  # rad/s: stands for "no limit" (PlaCo writes dt * v_max into its QP)


def _kinematic_urdf(urdf_path: Path) -> str:
    """URDF text without `<visual>` and `<collision>` elements.

    The baseline replaces the collision model with capsules and never draws, so the meshes are not needed: this
    skips resolving `package://` URIs (PlaCo's RobotWrapper has no package_dirs) and loading meshes (seconds).
    """
    root = ET.parse(urdf_path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    return ET.tostring(root, encoding="unicode")


def _check_mode(mode: str) -> None:
    if mode != MODE:
        raise ValueError(f"the PlaCo baseline supports only mode {MODE!r}, not {mode!r}")


class PlacoBaselineController:
    """Same interface as `HierarchicalController` in base-orientation mode."""

    def __init__(
        self,
        robot: RobotModel,
        capsules: CapsuleSet,
        settings: ControllerSettings,
        mode: str = MODE,
        scale_when_infeasible: bool = True,
    ):
        """`scale_when_infeasible=False` keeps the orientation task strictly hard: an infeasible step is then a
        "qp_failed" zero command."""
        _check_mode(mode)
        self.scale_when_infeasible = scale_when_infeasible
        self.robot = robot
        self.v_prev = np.zeros(robot.nv)  # only for braking to rest on `hold`
        self.capsules = capsules
        self.settings = settings
        self.mode = mode
        self.dt = settings.dt
        self.k_orientation = settings.k_orientation
        self.k_posture = settings.k_posture
        self.model = robot.model
        self.data = robot.model.createData()

        self.wrapper = placo.RobotWrapper(str(robot.package_dir), 0, _kinematic_urdf(robot.urdf_path))
        self._map_joints()
        self._set_limits()
        self._set_capsules()
        self.base_frame, self._R_base_frame = self._base_frame()
        self._build_solver()

        self.R_des = np.eye(3)
        self._q_d = robot.q_d[7:].copy()
        self.reset(robot.q_d)

    # --- model mapping ----------------------------------------------------------------------------------------
    def _map_joints(self) -> None:
        """Index maps between Pinocchio's q/v (RobotModel) and PlaCo's, by joint name.

        `placo_q[self.q_index] = q` and `v = placo_dq[self.v_index] / dt`. Joints PlaCo has but the RobotModel
        locked stay at their neutral value and are masked in the solver.
        """
        pm, m = self.wrapper.model, self.model
        if pm.nvs[1] != 6 or pm.nqs[1] != 7:
            raise RuntimeError("PlaCo's model has no free-flyer root joint")
        q_index, v_index = list(range(7)), list(range(6))
        for name in self.robot.joint_names:
            if not pm.existJointName(name):
                raise RuntimeError(f"joint {name!r} is in the RobotModel but not in PlaCo's model")
            j = pm.getJointId(name)
            q_index.append(pm.idx_qs[j])
            v_index.append(pm.idx_vs[j])
        self.q_index = np.array(q_index, dtype=int)
        self.v_index = np.array(v_index, dtype=int)
        self.locked = [pm.names[j] for j in range(2, pm.njoints) if not m.existJointName(pm.names[j])]
        self._placo_q = pin.neutral(pm)

    def to_placo_q(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        out = self._placo_q.copy() if out is None else out
        out[self.q_index] = q
        return out

    def from_placo_q(self, q_placo: np.ndarray) -> np.ndarray:
        return np.asarray(q_placo)[self.q_index]

    def to_placo_v(self, v: np.ndarray) -> np.ndarray:
        out = np.zeros(self.wrapper.model.nv)
        out[self.v_index] = v
        return out

    def from_placo_v(self, v_placo: np.ndarray) -> np.ndarray:
        return np.asarray(v_placo)[self.v_index]

    def _set_limits(self) -> None:
        """PlaCo reads its limits from its model: write `robot.limits` (with margin, capped velocities) there."""
        lim, w = self.robot.limits, self.wrapper
        for i, name in enumerate(self.robot.joint_names):
            w.set_joint_limits(name, float(lim.q_lower[i]), float(lim.q_upper[i]))
            v_max = float(lim.v_max[i])
            w.set_velocity_limit(name, v_max if np.isfinite(v_max) else _FINITE_VELOCITY)

    def _set_capsules(self) -> None:
        """Replace PlaCo's collision model, in place, by the CapsuleSet's capsules and listed pairs."""
        gm = self.wrapper.collision_model
        gm.removeAllCollisionPairs()
        while gm.ngeoms:
            gm.removeGeometryObject(gm.geometryObjects[gm.ngeoms - 1].name)
        self.capsules.add_to(gm, self.wrapper.model)

    def _base_frame(self) -> tuple[str, np.ndarray]:
        """The body frame of the root link (the orientation task's frame) and its rotation in the base joint."""
        pm = self.wrapper.model
        for frame in pm.frames:
            if frame.parentJoint == 1 and frame.type == pin.FrameType.BODY:
                return frame.name, frame.placement.rotation.copy()
        raise RuntimeError("no body frame on PlaCo's root joint")

    def _build_solver(self) -> None:
        s = self.settings
        solver = placo.KinematicsSolver(self.wrapper)
        solver.dt = self.dt
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        for name in self.locked:
            solver.mask_dof(name)
        self._momentum = solver.add_centroidal_momentum_task(np.zeros(3))
        self._momentum.configure("angular_momentum", "hard", 1.0)
        self._com = solver.add_com_task(np.zeros(3))
        self._com.configure("com", "hard", 1.0)
        self._orientation = solver.add_orientation_task(self.base_frame, np.eye(3))
        self._orientation.configure("base_orientation", "hard", 1.0)
        self._posture_names = list(self.robot.joint_names)
        self._posture = solver.add_joints_task()
        self._posture.set_joints(dict(zip(self._posture_names, self.robot.q_d[7:].tolist(), strict=True)))
        self._posture.configure("posture", "soft", 1.0)
        self._regularization = solver.add_regularization_task(s.eps)
        self._collisions = None
        if len(self.capsules.pairs):
            self._collisions = solver.add_avoid_self_collisions_constraint()
            self._collisions.configure("self_collisions", "hard", 1.0)
            self._collisions.self_collisions_margin = s.d_s
            self._collisions.self_collisions_trigger = max(s.d_activation, s.d_s)
        self.solver = solver

    # --- commands ---------------------------------------------------------------------------------------------
    def reset(self, q: np.ndarray, features=None) -> None:
        """At rest, the orientation target seeded from the current base orientation: nothing moves until a
        target changes. (The controller keeps no other state between steps.)"""
        self.v_prev = np.zeros(self.robot.nv)
        self.seed_targets(q)

    def seed_targets(self, q: np.ndarray, features=None) -> None:
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        self.R_des = d.oMi[1].rotation.copy()
        self.wrapper.state.q[:] = self.to_placo_q(q)  # also puts joints locked in RobotModel back at neutral

    def set_mode(self, mode: str, q: np.ndarray, features=None) -> None:
        _check_mode(mode)
        self.mode = mode
        self.seed_targets(q)

    def set_orientation_target(self, R_des: np.ndarray) -> None:
        self.R_des = np.array(R_des, dtype=float)

    def set_gains(self, lambda_: float | None = None, k_posture: float | None = None,
                  k_orientation: float | None = None, d_s: float | None = None) -> None:
        """`lambda_` (visual servoing) does not apply to this baseline and is ignored."""
        if k_posture is not None:
            self.k_posture = k_posture
        if k_orientation is not None:
            self.k_orientation = k_orientation
        if d_s is not None and self._collisions is not None:
            self._collisions.self_collisions_margin = d_s
            self._collisions.self_collisions_trigger = max(self.settings.d_activation, d_s)

    # --- the control step -------------------------------------------------------------------------------------
    def step(self, q: np.ndarray, features=None, hold: bool = False) -> StepResult:
        """One PlaCo solve at `q`; returns `v = dq / dt` in Pinocchio's convention. Does not integrate.

        `hold` (an operator's Stop) brakes every joint at `a_max` instead, the base from momentum conservation:
        PlaCo's problem has no acceleration limits to come to rest within."""
        if hold:
            return self._brake(q)
        clock = time.perf_counter
        m, d, dt = self.model, self.data, self.dt
        t0 = clock()
        Ag = pin.computeCentroidalMap(m, d, q)
        R = d.oMi[1].rotation
        state_q = self.wrapper.state.q
        state_q[self.q_index] = q
        self.wrapper.update_kinematics()
        t1 = clock()

        self._com.target_world = d.com[0]
        e = pin.log3(R.T @ self.R_des)
        self._orientation.R_world_frame = R @ pin.exp3(self.k_orientation * dt * e) @ self._R_base_frame
        q_j = q[7:]
        posture = q_j + (self.k_posture * dt) * (self._q_d - q_j)
        self._posture.set_joints(dict(zip(self._posture_names, posture.tolist(), strict=True)))
        t2 = clock()

        status, relaxed = "ok", ()
        dq = self._solve()
        if dq is None and self.scale_when_infeasible:
            self._orientation.configure("base_orientation", "scaled", 1.0)
            dq = self._solve()
            self._orientation.configure("base_orientation", "hard", 1.0)
            status, relaxed = "relaxed", ("base_orientation",)
        t3 = clock()
        if dq is None:
            v = np.zeros(m.nv)
            status, relaxed = "qp_failed", ()
        else:
            v = dq[self.v_index]
            v /= dt
        self.v_prev = v.copy()

        min_distance = float("inf")
        if len(self.capsules.pairs):
            min_distance = float(np.min(self.capsules.compute_distances(d)))
        t4 = clock()
        # "qp" is PlaCo's whole solve (its task and collision rows are built inside); "collision" is the
        # min-distance metric over the listed pairs.
        return StepResult(
            v=v,
            status=status,
            task_error=float(np.linalg.norm(e)),
            momentum_residual=float(np.linalg.norm(Ag @ v)),
            min_distance=min_distance,
            relaxed=relaxed,
            timing={"kinematics": t1 - t0, "tasks": t2 - t1, "qp": t3 - t2, "collision": t4 - t3},
        )

    def active_pairs(self) -> list[str]:
        """PlaCo builds its collision rows inside its solver and does not list them."""
        return []

    def active_constraints(self) -> tuple[str, ...]:
        """PlaCo does not expose which of its constraints bind."""
        return ()

    def _brake(self, q: np.ndarray) -> StepResult:
        m, d = self.model, self.data
        Ag = pin.computeCentroidalMap(m, d, q)
        lim = self.robot.limits
        v = self.v_prev.copy()
        step = lim.a_max * self.dt
        v[6:] -= np.clip(v[6:], -step, step)
        v[:6] = base_velocity_from_momentum(Ag, v[6:])
        self.v_prev = v
        R = d.oMi[1].rotation
        return StepResult(v=v.copy(), status="hold", task_error=float(np.linalg.norm(pin.log3(R.T @ self.R_des))),
                          momentum_residual=float(np.linalg.norm(Ag @ v)))

    def _solve(self) -> np.ndarray | None:
        """PlaCo raises RuntimeError("QPError: ...") on an infeasible QP."""
        try:
            dq = self.solver.solve(False)
        except RuntimeError:
            return None
        return dq if np.all(np.isfinite(dq)) else None
