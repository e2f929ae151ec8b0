"""Dynamic simulation in zero gravity (MuJoCo, RK4): the joints are driven by servos, the base moves only as
physics lets it.

Every control period the controller's command `v` (computed on the state this simulation measured) becomes the
servos' reference (`app.sim.servo`), and physics runs `dt / physics_dt` steps (a 1 kHz servo by default). Once
per period the feed-forward map is taken at the measured state and the reference part of the torque computed for
every physics step; each physics step then adds the PD part from the state at its start: one vector update and
`mj_step`. What comes back is the measured state `(q, v)` in Pinocchio's conventions.

Beside it runs the kinematic prediction: the same commands integrated by the controller's own model
(`KinematicSimulation`, momentum-conserving), whose joints are the servo reference's points. The angle between the
two base orientations is how far physics departs from what the controller believes.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pinocchio as pin

from app.model.robot_model import RobotModel
from app.sim.kinematic import make_kinematic_simulation
from app.sim.mujoco_model import MujocoState, build_model
from app.sim.servo import HermiteReference, JointServo, apparent_joint_inertia, hermite_basis

_DIVERGED = (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL),
             int(mujoco.mjtWarning.mjWARN_BADQPOS))


class DynamicSimulation:
    def __init__(self, robot: RobotModel, physics_dt: float = 1e-3, core: str = "compiled"):
        """`core`: the kinematic prediction's base solve, compiled or the Python reference."""
        self.robot = robot
        self.physics_dt = physics_dt
        self.model = build_model(robot, physics_dt, meshes=False)
        self.data = mujoco.MjData(self.model)
        self.state = MujocoState(robot, self.model)
        cfg = robot.config.dynamics
        self._perm = np.concatenate([np.arange(6), self.state.qvel_joints])  # Pinocchio dof order -> MuJoCo dof
        if self.model.nq != self.model.nv + 1:
            raise ValueError("the dynamic simulation takes a free base and 1-dof joints only")
        self._to_mj = np.argsort(self.state.qvel_joints)  # a joint vector in Pinocchio order -> MuJoCo's order
        self._perm_ix = np.ix_(self._perm, self._perm)
        self._basis: dict[tuple[int, float], tuple] = {}  # (steps per period, dt) -> sample times, Hermite basis
        self._M = np.zeros((self.model.nv, self.model.nv))
        self.set_servo(JointServo(self._joint_inertia(robot.q_d), cfg.servo_hz, cfg.damping_ratio, cfg.feedforward))
        self.prediction = make_kinematic_simulation(robot, core)
        self._pin_data = robot.model.createData()
        self.reset(robot.q_d)

    def _joint_inertia(self, q: np.ndarray) -> np.ndarray:
        """Apparent joint inertia at `q`, rotor inertias included (MuJoCo's mass matrix)."""
        self.state.to_mujoco(q, np.zeros(self.robot.nv), self.data.qpos, self.data.qvel)
        mujoco.mj_forward(self.model, self.data)
        return apparent_joint_inertia(self._mass_matrix())

    def set_servo(self, servo: JointServo) -> None:
        self.servo = servo
        self._kp, self._kd = servo.kp[self._to_mj], servo.kd[self._to_mj]

    def _mass_matrix(self) -> np.ndarray:
        mujoco.mj_fullM(self.model, self.data, self._M)
        return self._M[self._perm_ix]

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """At `q` with velocity `v` (default rest); the prediction starts from the same state."""
        v = np.zeros(self.robot.nv) if v is None else v
        d = self.data
        mujoco.mj_resetData(self.model, d)
        self.state.to_mujoco(q, v, d.qpos, d.qvel)
        mujoco.mj_forward(self.model, d)
        # The state as given, not read back: a round trip renormalises the quaternion in its last bits, and the
        # caller steps from the `q` it holds.
        self.q, self.v = np.array(q, dtype=float), np.array(v, dtype=float)
        self.reference = HermiteReference(self.q[7:])
        self.reference.v1 = v[6:].copy()
        self.q_pred = self.q.copy()
        self.time = 0.0
        self._last_map: tuple[np.ndarray, np.ndarray, float] | None = None  # the last period's (S, c, dt)
        self.timing = {"prediction_s": 0.0, "servo_s": 0.0, "physics_s": 0.0, "periods": 0}

    def step(self, q: np.ndarray, v_cmd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One control period under command `v_cmd`; `q` must be the state this simulation last returned (the
        controller acts on what was measured). Returns the measured `(q, v)`."""
        if not np.array_equal(q, self.q):
            raise ValueError("the dynamic simulation steps from its own measured state")
        ref = self.reference
        lim = self.robot.limits
        # The controller bounds each joint from where it was measured; the reference runs a tracking error ahead
        # of that, so near a limit its next point is kept inside the range (as a servo would refuse to go on).
        q1 = np.clip(ref.q1 + v_cmd[6:] * dt, np.minimum(lim.q_lower, ref.q1), np.maximum(lim.q_upper, ref.q1))
        v = v_cmd.copy()
        v[6:] = (q1 - ref.q1) / dt
        t0 = time.perf_counter()
        self.q_pred, _ = self.prediction.step(self.q_pred, v.copy(), dt)
        ref.next_period(v[6:], dt)
        t1 = time.perf_counter()
        m, d = self.model, self.data
        n_sub = max(1, round(dt / self.physics_dt))
        u = self._servo_controls(n_sub, dt)
        t2 = time.perf_counter()
        # A 1 kHz digital servo: the torque is computed from the state at each physics step's start and held
        # over it. (The PD law inside MuJoCo's RK4 stages, as an actuator, made the momentum drift 1e-5..1e-3.)
        tau, qpos, qvel, kp, kd = d.qfrc_applied, d.qpos[7:], d.qvel[6:], self._kp, self._kd
        for u_i in u:
            tau[6:] = u_i - kp * qpos - kd * qvel
            mujoco.mj_step(m, d)
        timing = self.timing
        timing["prediction_s"] += t1 - t0
        timing["servo_s"] += t2 - t1
        timing["physics_s"] += time.perf_counter() - t2
        timing["periods"] += 1
        self.time += n_sub * self.physics_dt
        bad = sum(d.warning[w].number for w in _DIVERGED)
        if bad:
            raise RuntimeError(f"the dynamic simulation diverged at t = {self.time:.3f} s (MuJoCo reset it): the servo "
                               f"gains are too stiff for physics_dt = {self.physics_dt} s")
        self.q, self.v = self.state.from_mujoco(d.qpos, d.qvel)
        return self.q, self.v

    def _servo_controls(self, n_sub: int, dt: float) -> np.ndarray:
        """The servo's reference part for each of the period's `n_sub` physics steps (n_sub x n, MuJoCo's joint
        order), sampled at each step's midpoint, with the feed-forward map taken at the measured state and moving
        on as it did over the last period (when that one had the same `dt`)."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)  # the mass matrix and bias at the measured state (mj_step leaves a stage's)
        S, c = self.servo.feedforward_map(self._mass_matrix(), d.qfrc_bias[self._perm])
        key = (n_sub, dt)
        if key not in self._basis:
            s = (np.arange(n_sub) + 0.5) * self.physics_dt / dt
            self._basis[key] = (s, hermite_basis(s, dt))
        s, B = self._basis[key]
        last = self._last_map
        trend = (s, S - last[0], c - last[1]) if last is not None and last[2] == dt else None
        self._last_map = (S, c, dt)
        q_ref, v_ref, a_ref = self.reference.sample_basis(B)
        return self.servo.controls(q_ref, v_ref, a_ref, S, c, trend)[:, self._to_mj]

    def integrated_momentum(self, q: np.ndarray, q_next: np.ndarray, dt: float) -> np.ndarray:
        """The momentum [linear; angular] of the simulated state after the step (physics conserves it, up to the
        integrator's error); the arguments are those of `KinematicSimulation.integrated_momentum`."""
        return self.momentum()

    def momentum(self) -> np.ndarray:
        return pin.computeCentroidalMomentum(self.robot.model, self._pin_data, self.q, self.v).vector.copy()

    def prediction_gap(self) -> float:
        """Angle (rad) between the simulated base orientation and the kinematic prediction's."""
        R = pin.Quaternion(self.q[3:7]).matrix()
        R_pred = pin.Quaternion(self.q_pred[3:7]).matrix()
        return float(np.linalg.norm(pin.log3(R.T @ R_pred)))

    def com(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.robot.model, self._pin_data, q).copy()
