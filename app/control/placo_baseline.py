"""A baseline controller on PlaCo's `KinematicsSolver`, for comparison with the strict hierarchy.

One weighted QP in joint displacements `dq` per step, in PlaCo. PlaCo solves for `dq` toward full-error targets,
so a gain is imposed by moving a task's target each step. In both modes:
- hard: zero centroidal angular momentum (`CentroidalMomentumTask`) and the CoM held where it is (`CoMTask`
  targeted at the current CoM each step, i.e. zero linear momentum, as the hierarchy's `A v = 0`);
- soft: posture toward `q_d` on a target moved by `k_posture dt (q_d - q)` (weight 1), plus a regularization
  `eps ||dq||^2` (the hierarchy's level-2 cost, times `dt^2`);
- constraints: PlaCo's joint position and velocity limits (`robot.limits`).

Base orientation: a hard `OrientationTask` on the root body, its target `R exp(k_orientation dt log(R^T R_des))`,
and PlaCo's self-collision constraint (margin `d_s`). An infeasible step is solved again with the task "scaled"
(PlaCo shrinks its step until the hard rows hold): status "relaxed", `relaxed == ("base_orientation",)`; if that
fails too, the command is zero ("qp_failed").

Visual servoing. PlaCo has no image-feature task and Python cannot subclass its `Task`; its
`JointSpaceHalfSpacesConstraint` (`A q <= b` on the joints, `A` and `b` rewritten in place each step) carries
the rows instead, the base eliminated through `A v = 0` (`v_b = -A_b^-1 A_j v_j`, exact: the momentum tasks are
hard):
- the feature task `J_s v = s_dot*`, `s_dot* = s_dot_d - lambda (s - s_d)`, `J_s = L(s, Z) J_cam` as in the
  hierarchy, soft, weight `FEATURE_WEIGHT`: each row twice, `<=` and `>=`, and PlaCo's soft inequality (a
  squared one-sided slack) makes the pair the least-squares cost `w (J_s dq - s_dot* dt)^2`. The posture (weight
  1) pulls on the image by about 1/w; a cost `SMOOTHING_WEIGHT ||dq_j - v_prev dt||^2` (in the posture's
  `JointsTask`: one target, the weighted mean) keeps the joints from reversing every step, as the hierarchy's `mu`
  terms do;
- hard: the hierarchy's joint bounds (position braking, velocity, acceleration) and its self-collision dampers
  (eq. 5): PlaCo has no acceleration limit, and its own collision constraint (reach `d_s` in one step) needs
  one. An infeasible step relaxes them in the hierarchy's order: the damper rates (soft, capped at reaching
  `d_s` this step: "self_collision_rate"), then the acceleration bounds ("acceleration_limits"); if that fails
  too, the joints brake at `a_max` ("qp_failed"). Lost features brake to rest ("hold"), as the hierarchy holds.
`vs_task="camera_frame"`, measured against it: the law's camera twist `v_c = L^+ s_dot*` moves a soft
`FrameTask` on the camera to `oMc exp6(v_c dt)`; under the joint limits the twist's least squares is not the
image's, and the error grew on the optical-axis turn (docs/benchmarks.md).

PlaCo loads the URDF into its own Pinocchio model; q and v are mapped to `RobotModel.model`'s by joint name.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import placo

from app.config.controller import ControllerSettings
from app.config.errors import Refusal
from app.control import checks
from app.control.constraints.acceleration_limits import AccelerationLimitConstraint
from app.control.constraints.joint_limits import JointLimitConstraint
from app.control.constraints.self_collision import CollisionRows, SelfCollisionConstraint
from app.control.kinematics import KinematicState
from app.control.tasks.visual_servoing import interaction_matrix
from app.control.types import StepResult
from app.model.camera import FeatureMeasurement
from app.model.capsules import CapsuleSet
from app.model.momentum import base_velocity_from_momentum
from app.model.robot_model import RobotModel

MODES = ("base_orientation", "visual_servoing")  # no "reorient": the gaits are the hierarchy's
VS = "visual_servoing"
VS_TASKS = ("features", "camera_frame")
FEATURE_WEIGHT = 1e7  # the feature task's weight against the posture's 1 (measured: docs/benchmarks.md)
SMOOTHING_WEIGHT = 500.0  # on `||dq_j - v_prev dt||^2` (measured likewise)
W_SLACK = 1e4 * FEATURE_WEIGHT  # a relaxed damper rate, as the hierarchy's slack weighs it against level 1
_FINITE_VELOCITY = 1e3  # rad/s: stands for "no limit" (PlaCo writes dt * v_max into its QP)
_FREE = 1e9  # the right-hand side of an unused half-space row
_EYE3 = np.eye(3)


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


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise Refusal("mode", f"the PlaCo baseline runs the modes {', '.join(MODES)}, not {mode!r}")
    return mode


class PlacoBaselineController:
    """Same interface as `HierarchicalController` in the base-orientation and visual-servoing modes."""

    def __init__(self, robot: RobotModel, capsules: CapsuleSet, settings: ControllerSettings,
                 mode: str = "base_orientation", scale_when_infeasible: bool = True, vs_task: str = "features",
                 feature_weight: float = FEATURE_WEIGHT, smoothing: float = SMOOTHING_WEIGHT):
        """`scale_when_infeasible=False` keeps the orientation task strictly hard: an infeasible step is then a
        "qp_failed" zero command. `vs_task`, `feature_weight` (the camera task's, for "camera_frame") and
        `smoothing` are there to measure the alternatives."""
        if vs_task not in VS_TASKS:
            raise ValueError(f"vs_task must be one of {', '.join(VS_TASKS)}, not {vs_task!r}")
        self.mode = _check_mode(mode)
        self.scale_when_infeasible = scale_when_infeasible
        self.vs_task, self.feature_weight, self.smoothing = vs_task, feature_weight, smoothing
        self.robot, self.capsules, self.settings, self.dt = robot, capsules, settings, settings.dt
        self.k_orientation, self.k_posture, self.lambda_ = settings.k_orientation, settings.k_posture, settings.lambda_
        self.model = robot.model
        self.state = KinematicState(robot)
        self.data = self.state.data
        self.limits = JointLimitConstraint(robot.limits, robot.nv, settings.dt, settings.xi)
        self.acceleration = AccelerationLimitConstraint(robot.limits, robot.nv, settings.dt)
        self.collision = SelfCollisionConstraint(capsules, settings.d_s, settings.d_activation, settings.xi,
                                                 robot.limits.a_max, settings.dt, settings.brake_fraction)

        self.wrapper = placo.RobotWrapper(str(robot.package_dir), 0, _kinematic_urdf(robot.urdf_path))
        self._map_joints()
        self._set_limits()
        self._set_capsules()
        self.base_frame, self._R_base_frame = self._base_frame()
        cam = robot.camera
        self._cMp = pin.SE3(cam.rotation, cam.translation).inverse()  # the camera's parent frame, seen from it
        self._solvers = {"base_orientation": self._orientation_solver(), VS: self._vs_solver(cam.parent_frame)}

        self.R_des = np.eye(3)
        self.s_d: np.ndarray | None = None  # N x 2
        self.s_dot_d: np.ndarray | None = None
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

    def _solver(self, primary) -> _ModeSolver:
        """A solver with the tasks both modes share (the momentum tasks, the posture, the regularization) and
        `primary(solver)`'s, in the order the orientation mode always had. One solver per mode on the same robot:
        PlaCo cannot switch a task off."""
        solver = placo.KinematicsSolver(self.wrapper)
        solver.dt = self.dt
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        for name in self.locked:
            solver.mask_dof(name)
        solver.add_centroidal_momentum_task(np.zeros(3)).configure("angular_momentum", "hard", 1.0)
        part = _ModeSolver(solver, solver.add_com_task(np.zeros(3)))
        part.com.configure("com", "hard", 1.0)
        part.primary = primary(solver)
        part.posture = solver.add_joints_task()
        part.posture.set_joints(dict(zip(self.robot.joint_names, self.robot.q_d[7:].tolist(), strict=True)))
        part.posture.configure("posture", "soft", 1.0)
        solver.add_regularization_task(self.settings.eps)
        return part

    def _orientation_solver(self) -> _ModeSolver:
        s = self.settings
        part = self._solver(lambda solver: solver.add_orientation_task(self.base_frame, np.eye(3)))
        part.primary.configure("base_orientation", "hard", 1.0)
        if len(self.capsules.pairs):
            part.collisions = part.solver.add_avoid_self_collisions_constraint()
            part.collisions.configure("self_collisions", "hard", 1.0)
            part.collisions.self_collisions_margin = s.d_s
            part.collisions.self_collisions_trigger = max(s.d_activation, s.d_s)
        return part

    def _vs_solver(self, camera_parent: str) -> _ModeSolver:
        def camera_frame(solver):  # else the feature rows, added at the first step: their number is the features'
            task = solver.add_frame_task(camera_parent, np.eye(4))
            task.configure(VS, "soft", self.feature_weight, self.feature_weight)
            return task

        part = self._solver(camera_frame if self.vs_task == "camera_frame" else lambda solver: None)
        n, pairs, solver = self.robot.n, len(self.capsules.pairs), part.solver
        part.box = self._half_spaces(solver, 2 * n, "joint_bounds")
        part.box.A[np.arange(2 * n), np.tile(self.q_index[7:], 2)] = np.repeat([1.0, -1.0], n)
        part.dampers = self._half_spaces(solver, pairs, "self_collision_dampers")
        part.caps = self._half_spaces(solver, pairs, "self_collision_caps")
        part.posture.configure("posture", "soft", 1.0 + self.smoothing)  # and the smoothing: see `step`
        return part

    def _half_spaces(self, solver: placo.KinematicsSolver, rows: int, name: str, priority: str = "hard",
                     weight: float = 1.0):
        """`A q <= b` on the joints (PlaCo: `A (q + dq) <= b`), every row free until written."""
        if rows == 0:
            return None
        c = solver.add_joint_space_half_spaces_constraint(np.zeros((rows, self.wrapper.model.nq)), np.full(rows, _FREE))
        c.configure(name, priority, weight)
        return c

    @property
    def solver(self) -> placo.KinematicsSolver:
        return self._solvers[self.mode].solver

    @property
    def _collisions(self):
        return self._solvers["base_orientation"].collisions

    # --- commands ---------------------------------------------------------------------------------------------
    def reset(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        """At rest, targets seeded from the current state: nothing moves until a target changes."""
        self.v_prev = np.zeros(self.robot.nv)  # for the acceleration bounds, and for braking to rest
        self._d_prev = None  # capsule pair distances at the previous step (the dampers' approach speeds)
        self._last_pairs: list[str] = []
        self.seed_targets(q, features)

    def seed_targets(self, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        self.R_des = d.oMi[1].rotation.copy()
        if features is not None:
            self.s_d = np.array(features.s, dtype=float)
            self.s_dot_d = None
        self.wrapper.state.q[:] = self.to_placo_q(q)  # also puts joints locked in RobotModel back at neutral

    def set_mode(self, mode: str, q: np.ndarray, features: FeatureMeasurement | None = None) -> None:
        self.mode = _check_mode(mode)
        self.seed_targets(q, features)

    def set_orientation_target(self, R_des: np.ndarray) -> None:
        self.R_des = checks.checked_rotation(R_des).copy()

    def set_feature_target(self, s_d: np.ndarray, s_dot_d: np.ndarray | None = None) -> None:
        """The desired image points and, when the target moves, their velocity (the law's feed-forward)."""
        s_d, s_dot_d = checks.checked_feature_target(s_d, s_dot_d, self.s_d)
        self.s_d = s_d.copy()
        self.s_dot_d = None if s_dot_d is None else s_dot_d.copy()

    def set_gains(self, lambda_: float | None = None, k_posture: float | None = None,
                  k_orientation: float | None = None, d_s: float | None = None) -> None:
        """Live gain changes, checked as the hierarchy checks them, all before any is applied."""
        lambda_, k_posture, k_orientation, d_s = checks.checked_gains(lambda_, k_posture, k_orientation, d_s,
                                                                       self.settings.d_activation)
        if lambda_ is not None:
            self.lambda_ = lambda_
        if k_posture is not None:
            self.k_posture = k_posture
        if k_orientation is not None:
            self.k_orientation = k_orientation
        if d_s is not None:
            self.collision.d_s = d_s
            self._collisions.self_collisions_margin = d_s
            self._collisions.self_collisions_trigger = max(self.settings.d_activation, d_s)

    # --- the control step -------------------------------------------------------------------------------------
    def s_dot_star(self, features: FeatureMeasurement) -> np.ndarray:
        """The image-based law's feature rate `s_dot_d - lambda (s - s_d)`, flattened (x0, y0, x1, ...)."""
        s_dot = -self.lambda_ * (features.s - self.s_d).ravel()
        return s_dot if self.s_dot_d is None else s_dot + self.s_dot_d.ravel()

    def step(self, q: np.ndarray, features: FeatureMeasurement | None = None, hold: bool = False) -> StepResult:
        """One PlaCo solve at `q`; returns `v = dq / dt` in Pinocchio's convention. Does not integrate.

        `hold` (an operator's Stop) brakes every joint at `a_max` instead, the base from momentum conservation;
        so do lost features in visual servoing (or none)."""
        vs = self.mode == VS
        if hold or (vs and (features is None or not features.all_visible or self.s_d is None)):
            return self._brake(q, features, lost=not hold)
        clock = time.perf_counter
        dt, state, part = self.dt, self.state, self._solvers[self.mode]
        t0 = clock()
        state.update(q)
        Ag, R = state.Ag, state.R_base
        self.wrapper.state.q[self.q_index] = q
        self.wrapper.update_kinematics()
        t1 = clock()

        part.com.target_world = state.data.com[0]
        q_j = q[7:]
        posture = (self.k_posture * dt) * (self._q_d - q_j)
        if vs:  # `||dq - a||^2 + w ||dq - b||^2` is `(1 + w) ||dq - (a + w b) / (1 + w)||^2` and a constant
            posture = (posture + (self.smoothing * dt) * self.v_prev[6:]) / (1.0 + self.smoothing)
        posture += q_j
        part.posture.set_joints(dict(zip(self.robot.joint_names, posture.tolist(), strict=True)))
        if vs:
            e = float(np.linalg.norm(features.s - self.s_d))
            coll = self._vs_rows(part, q, features)
        else:
            e_R = pin.log3(R.T @ self.R_des)
            e = float(np.linalg.norm(e_R))
            part.primary.R_world_frame = R @ pin.exp3(self.k_orientation * dt * e_R) @ self._R_base_frame
        t2 = clock()

        status, relaxed = "ok", ()
        dq = self._solve(part.solver)
        if dq is None and vs:
            dq, relaxed = self._relax(part, q, coll)
            status = "relaxed"
        elif dq is None and self.scale_when_infeasible:
            part.primary.configure("base_orientation", "scaled", 1.0)
            dq = self._solve(part.solver)
            part.primary.configure("base_orientation", "hard", 1.0)
            status, relaxed = "relaxed", ("base_orientation",)
        t3 = clock()
        timing = {"kinematics": t1 - t0, "tasks": t2 - t1, "qp": t3 - t2}
        if dq is None and vs:
            return self._brake(q, features, status="qp_failed", timing=timing)
        if dq is None:
            v = np.zeros(self.model.nv)
            status, relaxed = "qp_failed", ()
        else:
            v = dq[self.v_index]
            v /= dt
        self.v_prev = v.copy()

        min_distance = coll.min_distance if vs else float(np.min(self.capsules.compute_distances(state.data))) \
            if len(self.capsules.pairs) else float("inf")
        # "qp" is PlaCo's whole solve (it builds its task and collision rows inside); "collision" is the
        # min-distance metric over the listed pairs (orientation; the dampers' rows are in "tasks" in VS).
        timing["collision"] = clock() - t3
        return StepResult(v=v, status=status, task_error=e, momentum_residual=float(np.linalg.norm(Ag @ v)),
                          min_distance=min_distance, relaxed=relaxed, timing=timing)

    def _vs_rows(self, part: _ModeSolver, q: np.ndarray, features: FeatureMeasurement) -> CollisionRows:
        """This step's visual-servoing rows: the feature task (or the camera frame's target), the joint bounds
        and the dampers. Returns the dampers' rows."""
        state, dt = self.state, self.dt
        self._base_from_joints = np.linalg.solve(state.Ag[:, :6], state.Ag[:, 6:])
        if self.vs_task == "camera_frame":
            twist = np.linalg.pinv(interaction_matrix(features.s, features.Z)) @ self.s_dot_star(features)
            part.primary.T_world_frame = (state.oMc * pin.exp6(twist * dt) * self._cMp).homogeneous
        else:
            s_dot = self.s_dot_star(features)
            if part.primary is None or len(part.primary.b) != 2 * len(s_dot):
                if part.primary is not None:
                    part.solver.remove_constraint(part.primary)
                part.primary = self._half_spaces(part.solver, 2 * len(s_dot), VS, "soft", self.feature_weight)
            J_s = self._in_joints(interaction_matrix(features.s, features.Z) @ state.J_cam)
            self._write_rows(part.primary, np.vstack([J_s, -J_s]), q, np.concatenate([s_dot, -s_dot]))
        self._set_box(part.box, q)
        coll = self.collision.rows(state, self._d_prev)
        self._d_prev = coll.d_all
        self._last_pairs = coll.names
        self._G_j = self._in_joints(coll.G)
        if part.dampers is not None:
            self._write_rows(part.dampers, self._G_j, q, coll.h)
        return coll

    def _relax(self, part: _ModeSolver, q: np.ndarray, coll: CollisionRows) -> tuple[np.ndarray | None, tuple]:
        """The infeasible VS step again, relaxing in the hierarchy's order: the damper rates (soft, each pair
        still forbidden to reach `d_s` this step), then the acceleration bounds."""
        dq, relaxed = None, ()
        if len(coll.h):
            part.dampers.configure("self_collision_dampers", "soft", W_SLACK)
            self._write_rows(part.caps, self._G_j, q, np.maximum(coll.h, coll.h_max))
            dq = self._solve(part.solver)
            part.dampers.configure("self_collision_dampers", "hard", 1.0)
            relaxed = ("self_collision_rate",)
        if dq is None:
            self._set_box(part.box, q, acceleration=False)
            dq = self._solve(part.solver)
            relaxed = (*relaxed, "acceleration_limits")
        if part.caps is not None:
            self._write_rows(part.caps, self._G_j[:0], q, np.zeros(0))
        return dq, relaxed

    def _in_joints(self, J: np.ndarray) -> np.ndarray:
        """Rows on `v` as rows on the joints alone, under `A v = 0`."""
        return J[:, 6:] - J[:, :6] @ self._base_from_joints

    def _set_box(self, box, q: np.ndarray, acceleration: bool = True) -> None:
        """`lb dt <= dq_j <= ub dt`: the hierarchy's joint bounds (position braking, velocity, acceleration), the
        acceleration side dropped where it conflicts with the others, or everywhere (`acceleration=False`)."""
        limits, acc = self.limits.rows(self.state), self.acceleration.rows(self.state, self.v_prev)
        lb, ub, lb_acc, ub_acc = limits.lb, limits.ub, acc.lb, acc.ub
        lo, hi = lb[6:].copy(), ub[6:].copy()
        if acceleration:
            lo, hi = np.maximum(lo, lb_acc[6:]), np.minimum(hi, ub_acc[6:])
            bad = lo > hi
            lo[bad], hi[bad] = lb[6:][bad], ub[6:][bad]
        n, q_j = self.robot.n, q[7:]
        box.b[:n] = q_j + self.dt * hi
        box.b[n:] = -(q_j + self.dt * lo)

    def _write_rows(self, c, G_j: np.ndarray, q: np.ndarray, h: np.ndarray) -> None:
        """`G_j dq_j <= h dt` into PlaCo's `A q <= b` rows; the rows past `len(h)` free."""
        k = len(h)
        c.A[k:] = 0.0
        c.b[k:] = _FREE
        c.A[:k, self.q_index[7:]] = G_j
        c.b[:k] = G_j @ q[7:] + self.dt * h

    def active_pairs(self) -> list[str]:
        """The capsule pairs with a damper row at the last step (visual servoing); PlaCo's own collision rows
        (orientation) are built inside its solver and not listed."""
        return list(self._last_pairs) if self.mode == VS else []

    def active_constraints(self) -> tuple[str, ...]:
        """PlaCo does not expose which of its constraints bind."""
        return ()

    def _brake(self, q: np.ndarray, features: FeatureMeasurement | None, lost: bool = False, status: str = "hold",
               timing: dict | None = None) -> StepResult:
        """Every joint braked at `a_max` (PlaCo's problem has no acceleration limits to come to rest within), the
        base from momentum conservation."""
        m, d = self.model, self.data
        Ag = pin.computeCentroidalMap(m, d, q)
        v = self.v_prev.copy()
        step = self.robot.limits.a_max * self.dt
        v[6:] -= np.clip(v[6:], -step, step)
        v[:6] = base_velocity_from_momentum(Ag, v[6:])
        self.v_prev, self._d_prev = v, None
        error = float(np.linalg.norm(pin.log3(d.oMi[1].rotation.T @ self.R_des))) if self.mode != VS else \
            float(np.linalg.norm(features.s - self.s_d)) if features is not None and self.s_d is not None else 0.0
        return StepResult(v=v.copy(), status=status, task_error=error, momentum_residual=float(np.linalg.norm(Ag @ v)),
                          features_visible=not lost, timing=timing or {})

    @staticmethod
    def _solve(solver: placo.KinematicsSolver) -> np.ndarray | None:
        """PlaCo raises RuntimeError("QPError: ...") on an infeasible QP."""
        try:
            dq = solver.solve(False)
        except RuntimeError:
            return None
        return dq if np.all(np.isfinite(dq)) else None


class _ModeSolver:
    """One mode's PlaCo solver and the tasks and constraints its step rewrites."""

    def __init__(self, solver: placo.KinematicsSolver, com):
        self.solver, self.com = solver, com
        self.primary = self.posture = self.collisions = self.box = self.dampers = self.caps = None
