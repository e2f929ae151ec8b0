"""Reorientation beyond one reconfiguration: strokes from the gait library, then the one-shot controller.

The one-shot orientation task bends the robot into one reconfiguration until joints sit on their limits. For a
target beyond that, the controller runs strokes: a gait's loop as level 1 (`StrokeTask`, every hard constraint
in force, the base turned by momentum conservation alone), one cycle at a time. At the start of each cycle it
re-plans from the measured orientation: the gait and amplitude whose net rotation per cycle (body frame,
measured offline) leaves the smallest error to the current waypoint, or, once the error is within reach, the
one-shot task (level 1 orientation, level 2 posture back to `q_d`) finishes. A cycle is run with its phase
speed ramped up from rest and down to rest at its end when the next one uses another gait: the rotation of a
closed loop depends on its path only, not on its timing. For the same reason the phase slows down when the
joints lag behind the stroke (limits and dampers binding): the loop keeps its shape, and its rotation.

Rotations larger than 180 deg about one axis (a 360 deg yaw is the identity as a matrix) are given as waypoints
(`orientation_waypoints`): each is a rotation matrix less than 180 deg from the previous one.

Which: `mode = "reorient"` plans strokes whenever the error exceeds `finish_angle`; `base_orientation` runs the
one-shot task and turns to strokes by itself when the target is farther than `reach_angle` or when the one-shot
task stalls (no progress for `stall_s` with the error above `stall_angle`).

The planner wraps the one-shot controller, either core (`ControlCore`, protocol.py): it drives the core's
orientation target, its stroke reference and whether the stroke is level 1, and steps it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from app.control.protocol import ControlCore, DelegatingController
from app.gaits.loop import Gait
from app.model.momentum import base_velocity_from_momentum


@dataclass(frozen=True)
class ReorientSettings:
    # From 200 random G1 attitudes (seeds 1-3): finishing within 80 deg instead of 60 saves a stroke cycle where
    # the one-shot task is faster (median time to 1 deg 6.1 -> 4.9-5.1 s), and strokes beyond 90 deg instead of 100
    # spare the turns of 96-103 deg where the one-shot task stalls a few degrees short.
    finish_angle: float = np.radians(80.0)  # within this, the one-shot task finishes
    waypoint_angle: float = np.radians(45.0)  # within this of an intermediate waypoint, go on to the next
    reach_angle: float = np.radians(90.0)  # base_orientation: farther than this, strokes from the start
    stall_s: float = 1.0
    stall_angle: float = np.radians(1.0)  # a one-shot task stuck farther than this turns to strokes
    check_every: int = 10  # control steps between looks at the one-shot task's progress
    ramp_s: float = 0.3  # phase speed ramp from rest to the gait's rate
    scales: tuple[float, ...] = (0.5, 0.75, 1.0)
    approach_speed: float = 1.0  # rad/s, onto a loop's start posture
    finish_time_s: float = 2.0  # the one-shot finish, in the predicted time to target
    lag_free: float = 0.03  # rad of joint lag behind the stroke before its phase slows down
    lag_stop: float = 0.1  # rad more lag slows it to a fifth


@dataclass
class StrokePlan:
    """What the UI shows: the gait in progress, cycles done and planned, and the predicted time to target."""

    gait: str = ""
    scale: float = 1.0
    cycles_done: int = 0
    cycles_left: int = 0
    time_left_s: float = 0.0
    phase: str = "one-shot"  # "approach", "stroke", "one-shot"
    strokes: list[str] = field(default_factory=list)


def orientation_waypoints(R0: np.ndarray, rpy: np.ndarray, max_step: float = np.radians(150.0)) -> list[np.ndarray]:
    """Intermediate targets for a turn about one axis larger than `max_step` (`R0 Rz Ry Rx` as in scenarios)."""
    nonzero = np.flatnonzero(np.abs(rpy) > 1e-12)
    if len(nonzero) != 1 or abs(rpy[nonzero[0]]) <= max_step:
        return []
    axis = np.zeros(3)
    axis[nonzero[0]] = 1.0
    angle = float(rpy[nonzero[0]])
    m = int(np.ceil(abs(angle) / max_step))
    return [R0 @ pin.exp3(axis * angle * k / m) for k in range(1, m)]


class ReorientingController(DelegatingController):
    """The stroke planner over `core` (the Python reference or the compiled core): every command goes to the core,
    the step plans first."""

    def __init__(self, core: ControlCore, gaits: list[Gait] | None = None, reorient: ReorientSettings | None = None):
        super().__init__(core)
        self.gaits = gaits or []
        self.rs = reorient or ReorientSettings()
        self._waypoints: list[np.ndarray] = []
        self._goal = np.array(self.orientation.R_des, dtype=float)
        self._plan_data = self.robot.model.createData()
        self._reset_plan()

    def _reset_plan(self) -> None:
        self.plan = StrokePlan()
        self.stroking = False
        self._gait: Gait | None = None
        self._phi = 0.0
        self._phi_dot = 0.0
        self._last_cycle = True
        self._approach: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self._progress: list[tuple[float, float]] = []
        self._t = 0.0
        self._steps = 0

    def _restart(self) -> None:
        self._reset_plan()

    def _seeded(self) -> None:
        """The core's targets were seeded where the robot is: so is the goal."""
        self._goal = self.orientation.R_des.copy()
        self._waypoints = []

    def set_orientation_target(self, R_des, waypoints: list[np.ndarray] | None = None) -> None:
        """`waypoints`: rotations to pass on the way (a turn beyond 180 deg). A session sets its target every step:
        the same target again keeps the waypoints not yet passed and the progress measured so far."""
        super().set_orientation_target(R_des)
        moved = _angle(self._goal, self.orientation.R_des) > 1e-9
        if waypoints is not None or moved:
            self._waypoints = [np.asarray(R, dtype=float) for R in (waypoints or [])]
        self._goal = self.orientation.R_des.copy()
        if moved:
            self._progress = []

    # --- the step --------------------------------------------------------------------------------------------
    def step(self, q, features=None, hold=False):
        if hold or self.mode == "visual_servoing" or not self.gaits:
            if hold and self.stroking:
                self._reset_plan()
            return super().step(q, features, hold)
        dt = self.settings.dt
        self._t += dt
        self._steps += 1
        if not (self.stroking or self._waypoints or self.mode == "reorient"):
            # One-shot: the task's own error, looked at every few steps, says whether it stalls (then strokes
            # from the next step on); the control step stays as lean as the plain controller's.
            res = super().step(q, features, hold)
            if self._steps % self.rs.check_every == 0 and self._should_stroke(None, self._goal, res.task_error):
                self._start_cycle(q, pin.Quaternion(q[3:7]).matrix(), self._goal)
            return res
        R = pin.Quaternion(q[3:7]).matrix()
        goal = self._current_goal(R)
        if self.stroking:
            self._advance_stroke(q, R, goal, dt)
        else:
            self.orientation.R_des = goal
            if self._should_stroke(R, goal):
                self._start_cycle(q, R, goal)
        return super().step(q, features, hold)

    def _current_goal(self, R: np.ndarray) -> np.ndarray:
        while self._waypoints and _angle(R, self._waypoints[0]) < self.rs.waypoint_angle:
            self._waypoints.pop(0)
        return self._waypoints[0] if self._waypoints else self._goal

    def _should_stroke(self, R: np.ndarray | None, goal: np.ndarray, error: float | None = None) -> bool:
        error = _angle(R, goal) if error is None else error
        self._progress.append((self._t, error))
        while self._progress and self._progress[0][0] < self._t - self.rs.stall_s:
            self._progress.pop(0)
        t0, e0 = self._progress[0]
        stalled = error > self.rs.stall_angle and self._t - t0 >= 0.9 * self.rs.stall_s and e0 - error < 0.02 * e0
        if stalled:  # the one-shot task is stuck (joint limits, capsules): strokes, whatever the mode
            self._progress = []
            return True
        if error <= self.rs.finish_angle and not self._waypoints:
            return False
        return self.mode == "reorient" or bool(self._waypoints) or error > self.rs.reach_angle

    def _best_cycle(self, R: np.ndarray, goal: np.ndarray,
                    full: bool | None = None) -> tuple[Gait, float, float] | None:
        """The gait and scale leaving the smallest error after one cycle, if that beats stopping now (`full`: full
        strokes only, on the way to a further target; default: while waypoints remain)."""
        E = R.T @ goal
        best = None
        full = bool(self._waypoints) if full is None else full
        scales = (1.0,) if full else self.rs.scales
        for g in self.gaits:
            for k in scales:
                ratio = g.rotation_at_scale(k) / g.rotation[g.axis]
                after = _angle(pin.exp3(g.rotation * ratio), E)
                if best is None or after < best[2]:
                    best = (g, k, after)
        now = float(np.linalg.norm(pin.log3(E)))
        if best is None or best[2] > now - np.radians(2.0):
            return None
        return best

    def _start_cycle(self, q, R, goal) -> None:
        # Every loop starts at q_d: from a posture away from it (a stalled one-shot task), the way there turns the
        # base too, and usually gives back what that task gained: plan from where the approach will leave it.
        starting = self._gait is None or self._phi_dot == 0.0
        far = float(np.max(np.abs(self.robot.q_d[7:] - q[7:]))) > 0.02
        choice = self._best_cycle(self._after_approach(q) if starting and far else R, goal)
        if choice is None:
            self._finish(q)
            return
        g, k, _ = choice
        self.plan.scale = k  # every scale passes through the loop's start: the same gait goes on without stopping
        if self._gait is not g or self._phi_dot == 0.0:
            self._gait = g
            self._phi, self._phi_dot = 0.0, 0.0
            start = g.q(0.0, k)
            distance = float(np.max(np.abs(start - q[7:])))
            if distance > 0.02:
                self._approach = (q[7:].copy(), start, 0.0, max(0.3, distance / self.rs.approach_speed))
        self.stroking = True
        self.plan.gait = g.name
        self.plan.phase = "approach" if self._approach else "stroke"
        self.plan.strokes = [*self.plan.strokes[-99:], f"{g.name} x{k:g}"]  # the last 100, for a long session
        angle_left = _angle(R, goal) if not self._waypoints else _angle(R, goal) + sum(
            _angle(a, b) for a, b in zip([goal, *self._waypoints[1:]], [*self._waypoints[1:], self._goal],
                                         strict=False))
        per_cycle = abs(g.rotation_at_scale(k))
        self.plan.cycles_left = max(1, round(angle_left / max(per_cycle, 1e-6)))
        self.plan.time_left_s = self.plan.cycles_left * g.period_at_scale(k) + self.rs.finish_time_s
        R_next = R @ pin.exp3(g.rotation * (g.rotation_at_scale(k) / g.rotation[g.axis]))
        waypoints = list(self._waypoints)  # where the robot will be heading after this cycle
        while waypoints and _angle(R_next, waypoints[0]) < self.rs.waypoint_angle:
            waypoints.pop(0)
        goal_next = waypoints[0] if waypoints else self._goal
        finishing = not waypoints and _angle(R_next, goal_next) <= self.rs.finish_angle
        follow = None if finishing else self._best_cycle(R_next, goal_next, full=bool(waypoints))
        self._last_cycle = follow is None or follow[0] is not g

    def _after_approach(self, q: np.ndarray, steps: int = 20) -> np.ndarray:
        """The base orientation after the joints move straight from `q` to `q_d` at zero momentum (midpoint rule
        per substep, `v_b = -A_b^-1 A_j v_j`): what the approach to a loop's start does to the base."""
        m, d = self.robot.model, self._plan_data
        dq = np.zeros(self.robot.nv)
        dq[6:] = (self.robot.q_d[7:] - q[7:]) / steps
        q_k = q.copy()
        for _ in range(steps):
            dq[:6] = 0.0
            mid = pin.integrate(m, q_k, 0.5 * dq)
            dq[:6] = base_velocity_from_momentum(pin.computeCentroidalMap(m, d, mid), dq[6:])
            q_k = pin.integrate(m, q_k, dq)
        return pin.Quaternion(q_k[3:7]).matrix()

    def _finish(self, q) -> None:
        self.stroking = False
        self._gait = None
        self._phi_dot = 0.0
        self.plan.phase, self.plan.gait, self.plan.cycles_left = "one-shot", "", 0
        self.plan.time_left_s = 0.0
        self._progress = []
        self.orientation.R_des = self._goal if not self._waypoints else self._waypoints[0]

    def _advance_stroke(self, q, R, goal, dt) -> None:
        g, k = self._gait, self.plan.scale
        if self._approach is not None:
            q0, q1, t, duration = self._approach
            t += dt
            s = min(1.0, t / duration)
            blend = 3 * s**2 - 2 * s**3
            dblend = (6 * s - 6 * s**2) / duration
            self.stroke.set_reference(q0 + blend * (q1 - q0), dblend * (q1 - q0))
            self._approach = None if s >= 1.0 else (q0, q1, t, duration)
            if self._approach is None:
                self.plan.phase = "stroke"
            return
        omega = 2.0 * np.pi / g.period_at_scale(k)
        accel = omega / self.rs.ramp_s
        # Path following: the rotation is the path's, not the timing's, so when the joints fall behind the stroke
        # (limits and dampers binding) the phase slows down instead of the loop shrinking.
        lag = float(np.max(np.abs(self.stroke.q_ref - q[7:])))
        omega *= float(np.clip(1.0 - (lag - self.rs.lag_free) / self.rs.lag_stop, 0.2, 1.0))
        remaining = 2.0 * np.pi - self._phi
        if self._last_cycle and self._phi_dot**2 / (2.0 * accel) >= remaining:
            self._phi_dot = max(0.0, self._phi_dot - accel * dt) if remaining > 1e-9 else 0.0
            if remaining > 1e-9 and self._phi_dot < 1e-3:
                self._phi_dot = min(np.sqrt(2.0 * accel * remaining), omega)
        elif self._phi_dot > omega:  # a larger amplitude next: slower, within the ramp's rate
            self._phi_dot = max(omega, self._phi_dot - accel * dt)
        else:
            self._phi_dot = min(omega, self._phi_dot + accel * dt)
        self._phi = min(2.0 * np.pi, self._phi + self._phi_dot * dt)
        self.stroke.set_reference(g.q(self._phi, k), g.dq(self._phi, k) * self._phi_dot)
        if self._phi >= 2.0 * np.pi - 1e-9:
            self.plan.cycles_done += 1
            self._phi = 0.0
            if self._last_cycle:
                self._phi_dot = 0.0
            goal = self._current_goal(R)
            error = _angle(R, goal)
            if error <= self.rs.finish_angle and not self._waypoints:
                self._finish(q)
            else:
                self._start_cycle(q, R, goal)


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(Ra.T @ Rb)))
