"""The planner: one object owns the reduced model, the shooting problem and the solver; `plan` returns a `Plan`.

A plan starts from a measured state (`q`, the commanded `v`), is solved with BoxFDDP (the control's box holds
`a_max`), cold from rest the first time for a goal and warm-started from the previous plan shifted to the new
start time after that. The attitude is written relative to `R_ref`, the rotation halfway from the attitude where
a goal was first planned to the goal: kept while the goal stays, so a warm start needs no re-expression.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from app.config.controller import PlannerSettings
from app.model.capsules import CapsuleSet
from app.planner.kinematics import Bounds, ReducedKinematics

REG_INIT = 1e-9  # FDDP's own starting regularization
STATUSES = ("ok", "iteration_limit", "unsafe", "failed")  # unsafe: a predicted pair under d_s - 5 mm


@dataclass
class Plan:
    """A solved horizon. `xs`: knots x [phi, theta, w]; `us`: the accelerations between them; `q_held`: the joint part
    of `q` the plan starts from (the planned joints' entries are overwritten along the plan)."""

    t0: float  # s, the time of the state it starts from
    knot_dt: float
    planned: np.ndarray
    q_held: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    R_ref: np.ndarray
    R_goal: np.ndarray
    attitudes: np.ndarray  # knots x 3 x 3, predicted base rotation (world)
    errors: np.ndarray  # knots, predicted attitude error to the goal, rad
    min_distance: float  # m, predicted, over every pair and knot
    time_to_target_s: float | None  # from t0, when the predicted error falls within 1 deg for good
    solve_time_s: float
    iterations: int
    status: str
    cost: float
    K: np.ndarray | None = None  # knots x m x nx: the solver's feedback gains, u = us - K (x - xs)
    extras: dict = field(default_factory=dict)
    first_knot: int = 0  # a window of a solved plan (what a recording keeps): xs[0] is its knot `first_knot`
    knots: int = 0  # the solved plan's knots (0: len(us))

    def light(self) -> Plan:
        """This plan without its feedback gains (knots x m x nx floats, ten times the rest): what crosses a
        process boundary."""
        return dataclasses.replace(self, K=None, extras=dict(self.extras))

    def window(self, t: float, seconds: float) -> Plan:
        """What a recording keeps of a plan: the knots that `state_at` reads from `t` on for `seconds` (and the
        horizon's last, if within), without the gains, the predicted attitudes and errors; none for a plan that
        is not tracked (failed, unsafe). The same references, exactly, at a twentieth of the size."""
        h, N, f = self.knot_dt, self.n_knots, self.first_knot
        k0 = min(N - 1, max(0, int(np.floor((t - self.t0) / h + 1e-9))))
        k1 = k0 - 1 if self.status in ("failed", "unsafe") else min(N, k0 + int(np.ceil(seconds / h)) + 1)
        return dataclasses.replace(self, xs=self.xs[k0 - f:k1 + 1 - f], us=self.us[k0 - f:max(k0, k1) - f],
                                   attitudes=np.zeros((0, 3, 3)), errors=np.zeros(0), K=None,
                                   extras=dict(self.extras), first_knot=k0, knots=N)

    @property
    def m(self) -> int:
        return len(self.planned)

    @property
    def n_knots(self) -> int:
        return self.knots or len(self.us)

    @property
    def duration(self) -> float:
        return self.knot_dt * self.n_knots

    def _x(self, k: int) -> np.ndarray:
        i = k - self.first_knot
        if not 0 <= i < len(self.xs):
            raise IndexError(f"knot {k} is outside this plan's window (knots {self.first_knot} to "
                             f"{self.first_knot + len(self.xs) - 1})")
        return self.xs[i]

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`phi`, `theta`, `w` and `a` at time `t` (constant acceleration within a knot; `phi` interpolated
        linearly between knots); past the horizon, the last knot at rest."""
        tau = t - self.t0
        N, h, m = self.n_knots, self.knot_dt, self.m
        if tau >= N * h:
            x = self._x(N)
            return x[:3], x[3:3 + m], np.zeros(m), np.zeros(m)
        k = min(N - 1, max(0, int(np.floor(tau / h + 1e-9))))  # a knot's start time falls in that knot
        s = min(h, max(0.0, tau - k * h))
        x, a = self._x(k), self.us[k - self.first_knot]
        theta, w = x[3:3 + m], x[3 + m:]
        phi = x[:3] + (self._x(k + 1)[:3] - x[:3]) * (s / h)
        return phi, theta + w * s + a * (s * s / 2), w + a * s, a

    def policy(self, t: float, knots: int, h: float, R_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan as a guess for one starting at `t` (knots of `h`, attitudes relative to `R_ref`): at each knot's
        start the controls `us`, the states `xs` and the gains `K` of `u = us - K (x - xs)`."""
        m, nx = self.m, 3 + 2 * self.m
        us, xs, K = np.zeros((knots, m)), np.zeros((knots, nx)), np.zeros((knots, m, nx))
        E = R_ref.T @ self.R_ref
        shift = (t - self.t0) / self.knot_dt
        aligned = abs(h - self.knot_dt) < 1e-12 and abs(shift - round(shift)) < 1e-6
        for k in range(knots):
            tk = t + k * h
            phi, theta, w, a = self.state_at(tk)
            if not aligned:  # a start off this plan's knot grid (live, a replan every 40 ms against 100 ms
                # knots): the acceleration that gives the plan's velocity at the next knot; its knots' own,
                # shifted, roll out a drifting guess (measured: a third of the replans unsafe, not a tenth)
                a = (self.state_at(tk + h)[2] - w) / h
            us[k] = a
            xs[k] = np.concatenate([pin.log3(E @ pin.exp3(phi)), theta, w])
            if self.K is not None and tk - self.t0 < self.duration:
                K[k] = self.K[min(len(self.K) - 1, int(np.floor((tk - self.t0) / self.knot_dt + 1e-9)))]
        return us, xs, K

    _ARRAYS = ("planned", "q_held", "xs", "us", "R_ref", "R_goal", "attitudes", "errors")

    def to_json(self) -> dict:
        """Without the gains; floats as Python's repr writes them, which reads back exactly."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "K"}
        for key in self._ARRAYS:
            out[key] = np.asarray(out[key]).tolist()
        out["extras"] = {k: v for k, v in self.extras.items() if isinstance(v, (int, float, str))}
        for key in ("t0", "knot_dt", "min_distance", "solve_time_s", "cost"):
            out[key] = float(out[key]) if np.isfinite(out[key]) else None
        if out["time_to_target_s"] is not None:
            out["time_to_target_s"] = float(out["time_to_target_s"])
        return out

    @classmethod
    def from_json(cls, d: dict) -> Plan:
        d = dict(d)
        for key in cls._ARRAYS:
            d[key] = np.asarray(d[key], dtype=int if key == "planned" else float)
        for key in ("min_distance", "cost"):
            if d[key] is None:
                d[key] = float("inf") if key == "min_distance" else float("nan")
        return cls(**d)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The joint reference at time `t`: `q_ref` (joint part, n) and `v_ref` (n); held joints at rest."""
        _, theta, w, _ = self.state_at(t)
        q_ref = self.q_held.copy()
        v_ref = np.zeros_like(q_ref)
        q_ref[self.planned] = theta
        v_ref[self.planned] = w
        return q_ref, v_ref


def planned_joints(robot, names: tuple[str, ...] | None = None) -> np.ndarray:
    """Indices (joint part) of the joints the planner moves: by default the robot's gait joints."""
    names = names or robot.config.gait_joints or tuple(robot.joint_names)
    return np.array([robot.joint_index(j) for j in names], dtype=int)


class Planner:
    """Owns every piece of planning state: the model (compiled or Python, `settings.model`), the problem, the solver
    and the goal's `R_ref`."""

    def __init__(self, robot, capsules: CapsuleSet, settings: PlannerSettings | None = None, d_s: float = 0.03,
                 planned: np.ndarray | None = None):
        self.robot = robot
        self.settings = s = settings or PlannerSettings()
        self.planned = planned_joints(robot) if planned is None else np.asarray(planned, dtype=int)
        P = self.planned
        lim = robot.limits
        self.bounds = Bounds(lim.q_lower[P], lim.q_upper[P], s.speed_fraction * lim.v_max[P],
                             s.accel_fraction * lim.a_max[P], robot.q_d[7 + P], d_s + s.clearance)
        self.kin = ReducedKinematics(robot, capsules, P)
        self.d_unsafe = d_s - 0.005  # a plan closer than this at any knot is not tracked (issue 20's plan bound)
        self.nx = 3 + 2 * len(P)
        self.core = None
        if s.model == "compiled":
            from app.planner.compiled import make_compiled

            self.core = make_compiled(robot, capsules, P, self.bounds, s)
        else:
            import crocoddyl

            from app.planner.model import ReorientAction

            N = s.knots
            self.running = [ReorientAction(self.kin, self.bounds, s, s.knot_dt) for _ in range(N)]
            self.terminal = ReorientAction(self.kin, self.bounds, s, s.knot_dt, terminal=True)
            self.problem = crocoddyl.ShootingProblem(np.zeros(self.nx), self.running, self.terminal)
            self.solver = crocoddyl.SolverBoxFDDP(self.problem)
        self._goal: np.ndarray | None = None
        self._posture = False
        self.R_ref = np.eye(3)

    def reset(self) -> None:
        self._goal = None

    def _set_goal(self, R: np.ndarray, R_goal: np.ndarray, anchor: np.ndarray | None = None,
                  posture: bool = False) -> bool:
        """True when the goal is new: then the chart is centred on `anchor` (halfway along the way the turn is to
        go; default halfway along the shortest way from `R`), and kept while the goal stays. `posture`: the goal
        holds at `q_d` only (the posture weights raised by `w_posture_goal` and `w_posture_terminal`)."""
        if self._goal is not None and np.abs(self._goal - R_goal).max() < 1e-12 and posture == self._posture:
            phi = pin.log3(self.R_ref.T @ R)
            if np.linalg.norm(phi) < np.radians(135.0):
                return False
            anchor = None  # far from the centre (a disturbance): re-centred on the shortest way
        self._goal = R_goal.copy()
        self._posture = posture
        weights = (self.settings.w_posture_goal, self.settings.w_posture_terminal) if posture else (0.0, 0.0)
        self.R_ref = R @ pin.exp3(0.5 * pin.log3(R.T @ R_goal)) if anchor is None else np.array(anchor, dtype=float)
        if self.core is not None:
            self.core.set_goal(pin.log3(self.R_ref.T @ R_goal), *weights)
        else:
            for mdl in [*self.running, self.terminal]:
                mdl.set_goal(self.R_ref, R_goal, *weights)
        return True

    def _solve(self, x0: np.ndarray, us: np.ndarray, xs: np.ndarray, K: np.ndarray, iterations: int,
               q_joints: np.ndarray, reg: float, d_guard: float = -np.inf):
        """(xs, us, K, iterations, cost, status, closest pair per knot, final regularization, iterates undone) from
        `x0`, the guess rolled out under the policy `u = clip(us - K (x - xs))`: every FDDP iterate is then a
        rollout, a plan wherever it stops. `reg`: FDDP's regularization to start from. `d_guard` finite: guarded,
        iterate by iterate; an iterate that brings a pair under `d_guard` is undone, and the next try starts from
        ten times the regularization (FDDP's soft collision cost lets its first steps toward a new goal cut through
        the capsules: measured, a third of a live new goal's first plans); a guess that does not keep `d_guard` is
        returned untouched, with no iteration."""
        th_stop = 1e-6
        N, m, nx = len(us), len(self.planned), self.nx
        if self.core is not None:
            self.core.set_held(q_joints)
            xs, us, K, it, cost, converged, error, d_knots, reg, undone = self.core.solve(
                x0, np.ascontiguousarray(us), np.ascontiguousarray(xs), np.ascontiguousarray(K.reshape(N * m, nx)),
                iterations, th_stop, reg, d_guard)
            status = "failed" if error else ("ok" if converged else "iteration_limit")
            return xs, us, K.reshape(N, m, nx), it, cost, status, d_knots, reg, undone
        self.kin.set_held(q_joints)
        self.problem.x0 = x0
        lim = self.bounds.a_limit
        guess_x, guess_u = [x0], []
        for k in range(N):
            guess_u.append(np.clip(us[k] - K[k] @ (guess_x[k] - xs[k]), -lim, lim))
            guess_x.append(self.running[0].step(guess_x[k], guess_u[k]))
        self.solver.th_stop = th_stop
        guarded = np.isfinite(d_guard)
        converged, spent, undone, cost = False, 0, 0, float("nan")
        try:
            if not guarded:
                converged = self.solver.solve(guess_x, guess_u, iterations, True, reg)
            else:
                cost, d_kept = float(self.problem.calc(guess_x, guess_u)), self._closest(guess_x)
                while spent < iterations and not converged and d_kept >= d_guard:
                    done = self.solver.solve(guess_x, guess_u, 1, True, reg)
                    spent += 1
                    d = self._closest(self.solver.xs)
                    if d < d_guard:
                        reg = min(10.0 * max(reg, self.solver.preg), self.solver.reg_max)
                        undone += 1
                        continue
                    converged = done
                    guess_x, guess_u, K = list(self.solver.xs), list(self.solver.us), np.array(self.solver.K)
                    cost, reg, d_kept = float(self.solver.cost), float(self.solver.preg), d
            status = "ok" if converged else "iteration_limit"
        except Exception:
            status = "failed"
        if not guarded:  # where the solver stopped, thrown or not
            guess_x, guess_u, K = list(self.solver.xs), list(self.solver.us), np.array(self.solver.K)
            spent, cost, reg = self.solver.iter, float(self.solver.cost), float(self.solver.preg)
        xs, us = np.array(guess_x), np.array(guess_u)
        d_knots = np.array([self.kin.distances(x[3:3 + m]).min() if np.isfinite(x).all() else -np.inf for x in xs])
        return xs, us, np.asarray(K).reshape(N, m, nx), spent, cost, status, d_knots, reg, undone

    def _closest(self, xs) -> float:
        m = len(self.planned)
        return min(float(self.kin.distances(x[3:3 + m]).min()) if np.isfinite(x).all() else -np.inf for x in xs)

    def plan(self, q: np.ndarray, v: np.ndarray, goal_R: np.ndarray, t: float = 0.0, warm: Plan | None = None,
             anchor: np.ndarray | None = None, iterations: int | None = None, reg: float = REG_INIT,
             guard: bool = False, posture: bool = False) -> Plan:
        """Solve from `q` and the joint velocities in `v` (nv) at time `t`, toward the base attitude `goal_R`
        (`anchor`: for a new goal, the attitude halfway along the way to turn, default the shortest way's).
        `iterations`: at most this many, in place of the settings' (cold, new goal or warm); `reg`: FDDP's
        regularization to start from (a solve continued from a plan starts from the one it ended with, in
        `extras["reg"]`: its first iterations are not spent raising it again). `guard`: no iterate that brings a
        pair under the plan bound (`d_unsafe`), from a guess that keeps it (`_solve`): the previous plan's, else
        the braking guess, else (the robot itself that close) unguarded: a goal's first plan sent live is then
        safe. `posture`: the goal holds at `q_d` only (an image target's attitude): the plan ends there too."""
        s, P, m = self.settings, self.planned, len(self.planned)
        R = pin.Quaternion(q[3:7]).normalized().matrix()
        new_goal = self._set_goal(R, np.asarray(goal_R, dtype=float), anchor, posture)
        theta, w = q[7 + P], v[6 + P]
        warm_ok = warm is not None and warm.m == m
        if warm_ok:
            # The joints start where the previous plan's reference is now, when the robot is close to it: the QP's
            # velocity carries its pull back onto the reference (k_track times the lag), and a double integrator
            # rolled out from that velocity drifts over the horizon; the attitude is always the measured one.
            _, theta_ref, w_ref, _ = warm.state_at(t)
            if np.max(np.abs(theta_ref - theta)) <= s.resync_lag:
                theta, w = theta_ref, w_ref
        x0 = np.concatenate([pin.log3(self.R_ref.T @ R), theta, w])
        N, h = s.knots, s.knot_dt
        if warm_ok:
            # The previous plan from the new start time, under its own feedback: rolled out from x0 it stays near
            # the path that plan found (the shifted controls alone drift from a start off that path, and a few
            # iterations do not bring a guess back out of the capsules).
            guess = warm.policy(t, N, h, self.R_ref)
        else:
            guess = self._braking(x0)
        if iterations is None:
            iterations = s.max_iterations if not warm_ok else (s.switch_iterations if new_goal else
                                                               s.warm_iterations)
        q_joints = np.ascontiguousarray(q[7:], dtype=float)
        start = time.perf_counter()
        d_guard = self.d_unsafe if guard else -np.inf

        def solve(guess, bound):
            return self._solve(x0, *guess, iterations, q_joints, reg, bound)

        out = solve(guess, d_guard)
        if guard and out[3] == 0 < iterations and warm_ok:
            # The previous plan, rolled out from here, cuts through the capsules (a plan that has not been tracked
            # for a while: its feedback from a state far from its path): from the braking guess instead.
            out = solve(self._braking(x0), d_guard)
        if guard and out[3] == 0 < iterations:  # no guess keeps the bound: unguarded, to come out
            out = solve(self._braking(x0), -np.inf)
        xs, us, K, it, cost, status, d_knots, reg, undone = out
        elapsed = time.perf_counter() - start
        if not (np.isfinite(xs).all() and np.isfinite(us).all()):
            status = "failed"
        plan = self._make_plan(t, q, xs, us, K, elapsed, status, it, cost, d_knots)
        plan.extras["reg"] = float(reg)
        plan.extras["undone"] = int(undone)  # of its iterations (guarded): the plan moved only if fewer
        return plan

    def _braking(self, x0: np.ndarray):
        """From a moving start, a guess that brings the joints to rest where they are (zero accelerations would
        carry them on at their speed for the whole horizon): (us, xs, K)."""
        N, m = self.settings.knots, len(self.planned)
        us, xs = np.zeros((N, m)), np.repeat(np.concatenate([x0[:3 + m], np.zeros(m)])[None], N, axis=0)
        K = np.zeros((N, m, self.nx))
        K[:, :, 3 + m:] = np.eye(m) / self.settings.brake_s
        return us, xs, K

    def _make_plan(self, t, q, xs, us, K, elapsed, status, iterations, cost, d_knots) -> Plan:
        attitudes = np.array([self.R_ref @ pin.exp3(x[:3]) for x in xs]) if status != "failed" else \
            np.repeat(self.R_ref[None], len(xs), axis=0)
        errors = np.array([np.linalg.norm(pin.log3(self._goal.T @ Rk)) for Rk in attitudes])
        outside = np.flatnonzero(errors >= np.radians(1.0))
        if len(outside) == 0:
            ttt = 0.0
        elif outside[-1] + 1 < len(errors):
            ttt = (outside[-1] + 1) * self.settings.knot_dt
        else:
            ttt = None
        d_min = float(np.min(d_knots))
        if status != "failed" and d_min < self.d_unsafe:
            status = "unsafe"
        return Plan(t0=t, knot_dt=self.settings.knot_dt, planned=self.planned, q_held=q[7:].copy(), xs=xs, us=us,
                    R_ref=self.R_ref.copy(), R_goal=self._goal.copy(), attitudes=attitudes, errors=errors,
                    min_distance=d_min, time_to_target_s=ttt, solve_time_s=elapsed, iterations=int(iterations),
                    status=status, cost=float(cost), K=K)
