"""The reduced model as a Crocoddyl action model (the readable reference of the compiled one).

State `x = [phi, theta, w]`: the base attitude as `R = R_ref exp3(phi)` (`R_ref` halfway between the start and the
goal, so `|phi|` stays near 90 deg at most, far from log3's singularity at 180), the planned joints and their
velocities. Control `a`: the planned joints' accelerations, box-bounded by `a_max` in the solver (BoxFDDP). One
knot of length `h` moves the joints at constant acceleration and turns the base by momentum conservation alone,
with the midpoint rule (as the kinematic simulation):

    theta_m = theta + w h/2 + a h^2/8,  w_m = w + a h/2,  Omega = h omega(theta_m, w_m)
    phi+ = log3(exp3(phi) exp3(Omega)),  theta+ = theta + w h + a h^2/2,  w+ = w + a h

Residuals (cost = h sum 1/2 weight r^2 on a running knot, without `h` at the terminal one): the attitude error
in the chart, `phi - phi_goal` (smooth along the whole turn, a 180 deg one too: the chart's centre `R_ref` is
halfway along the way the turn goes, and its direction), the accelerations, the velocities, the posture (to
`q_d`; raised by `posture_goal` on the running knots and `posture_terminal` on the last for a goal that holds
at `q_d` only, as an image target's attitude), and penalties that are zero inside the limits: joint ranges,
`speed_fraction v_max`, and every listed capsule pair closer than `d_s + clearance`.
Hessians are Gauss-Newton (J^T W J).
"""

from __future__ import annotations

import crocoddyl
import numpy as np
import pinocchio as pin

from app.config.controller import PlannerSettings
from app.planner.kinematics import Bounds, ReducedKinematics


def below(x: np.ndarray, lower: np.ndarray) -> np.ndarray:
    return np.minimum(x - lower, 0.0)


def outside(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    return np.minimum(x - lower, 0.0) + np.maximum(x - upper, 0.0)


class ReorientAction(crocoddyl.ActionModelAbstract):
    """One knot (running) or the horizon's end (terminal, `h = 0`: no motion, its own weights)."""

    def __init__(self, kin: ReducedKinematics, bounds: Bounds, s: PlannerSettings, h: float, terminal: bool = False):
        m = len(kin.planned)
        super().__init__(crocoddyl.StateVector(3 + 2 * m), m, 1)
        self.kin, self.b, self.s, self.m = kin, bounds, s, m
        self.h = 0.0 if terminal else h
        self.terminal = terminal
        self.scale = 1.0 if terminal else h
        self.phi_goal = np.zeros(3)  # the goal in the chart: R_goal = R_ref exp3(phi_goal)
        self.posture_goal = self.posture_terminal = 0.0
        self.u_lb, self.u_ub = -bounds.a_limit, bounds.a_limit

    def set_goal(self, R_ref: np.ndarray, R_goal: np.ndarray, posture_goal: float = 0.0,
                 posture_terminal: float = 0.0) -> None:
        self.phi_goal = pin.log3(R_ref.T @ R_goal)
        self.posture_goal, self.posture_terminal = posture_goal, posture_terminal

    # --- the pieces -----------------------------------------------------------------------------------------
    def split(self, x):
        m = self.m
        return x[:3], x[3:3 + m], x[3 + m:]

    def weights(self):
        s = self.s
        if self.terminal:
            return s.w_attitude_terminal, 0.0, s.w_velocity_terminal
        return s.w_attitude, s.w_accel, s.w_velocity

    def residuals(self, x, u):
        """The stacked residuals and their weights (attitude 3, accel m, velocity m, posture m, limits m,
        speed m, pairs P)."""
        phi, theta, w = self.split(x)
        b, s = self.b, self.s
        w_att, w_acc, w_vel = self.weights()
        d = self.kin.distances(theta)
        r = np.concatenate([phi - self.phi_goal, u if u is not None else np.zeros(self.m), w,
                            theta - b.theta_d, outside(theta, b.q_lower, b.q_upper), outside(w, -b.v_limit,
                                                                                            b.v_limit),
                            below(d, b.d_min)])
        m, P = self.m, len(d)
        w_pos = s.w_posture + (self.posture_terminal if self.terminal else self.posture_goal)
        weights = np.concatenate([np.full(3, w_att), np.full(m, w_acc), np.full(m, w_vel), np.full(m, w_pos),
                                  np.full(m, s.w_limits), np.full(m, s.w_speed), np.full(P, s.w_collision)])
        return r, weights

    def residual_jacobians(self, x, u):
        """`dr/dx` and `dr/du` of `residuals`."""
        _, theta, w = self.split(x)
        b, m = self.b, self.m
        d, Jd = self.kin.distance_derivatives(theta)
        nx = 3 + 2 * m
        P = len(d)
        Rx = np.zeros((3 + 5 * m + P, nx))
        Ru = np.zeros((3 + 5 * m + P, m))
        Rx[:3, :3] = np.eye(3)
        Ru[3:3 + m] = np.eye(m) if u is not None else 0.0
        Rx[3 + m:3 + 2 * m, 3 + m:] = np.eye(m)
        Rx[3 + 2 * m:3 + 3 * m, 3:3 + m] = np.eye(m)
        Rx[3 + 3 * m:3 + 4 * m, 3:3 + m] = np.diag(((theta < b.q_lower) | (theta > b.q_upper)).astype(float))
        Rx[3 + 4 * m:3 + 5 * m, 3 + m:] = np.diag(((w < -b.v_limit) | (w > b.v_limit)).astype(float))
        Rx[3 + 5 * m:, 3:3 + m] = Jd * (d < b.d_min)[:, None]
        return Rx, Ru

    def midpoint(self, x, u):
        """`theta_m`, `w_m`: the knot's midpoint, where the base's turn is evaluated."""
        _, theta, w = self.split(x)
        h = self.h
        return theta + w * (h / 2) + u * (h * h / 8), w + u * (h / 2)

    def step(self, x, u):
        """The next state, and what `step_derivatives` needs."""
        phi, theta, w = self.split(x)
        h = self.h
        theta_m, w_m = self.midpoint(x, u)
        Omega = h * self.kin.omega(theta_m, w_m)
        phi_next = pin.log3(pin.exp3(phi) @ pin.exp3(Omega))
        return np.concatenate([phi_next, theta + w * h + u * (h * h / 2), w + u * h])

    def step_derivatives(self, x, u):
        phi = x[:3]
        h, m = self.h, self.m
        theta_m, w_m = self.midpoint(x, u)
        omega, W_theta, W_w = self.kin.omega_derivatives(theta_m, w_m)
        Omega = h * omega
        D = pin.exp3(Omega)
        R_next = pin.exp3(phi) @ D
        Jl = pin.Jlog3(R_next)
        JO = Jl @ pin.Jexp3(Omega)
        nx = 3 + 2 * m
        Fx = np.zeros((nx, nx))
        Fu = np.zeros((nx, m))
        Fx[:3, :3] = Jl @ D.T @ pin.Jexp3(phi)
        Fx[:3, 3:3 + m] = h * JO @ W_theta
        Fx[:3, 3 + m:] = h * JO @ (W_theta * (h / 2) + W_w)
        Fu[:3] = h * JO @ (W_theta * (h * h / 8) + W_w * (h / 2))
        eye = np.eye(m)
        Fx[3:3 + m, 3:3 + m] = eye
        Fx[3:3 + m, 3 + m:] = h * eye
        Fx[3 + m:, 3 + m:] = eye
        Fu[3:3 + m] = (h * h / 2) * eye
        Fu[3 + m:] = h * eye
        return Fx, Fu

    # --- Crocoddyl's interface ------------------------------------------------------------------------------
    def calc(self, data, x, u=None):
        if self.terminal or u is None:
            data.xnext[:] = x
            r, weights = self.residuals(x, None)
        else:
            data.xnext[:] = self.step(x, u)
            r, weights = self.residuals(x, u)
        data.cost = 0.5 * self.scale * float(weights @ (r * r))

    def calcDiff(self, data, x, u=None):
        terminal = self.terminal or u is None
        r, weights = self.residuals(x, None if terminal else u)
        Rx, Ru = self.residual_jacobians(x, None if terminal else u)
        wr = self.scale * weights * r
        WRx = (self.scale * weights)[:, None] * Rx
        data.Lx[:] = Rx.T @ wr
        data.Lxx[:, :] = Rx.T @ WRx
        if terminal:
            return
        Fx, Fu = self.step_derivatives(x, u)
        data.Fx[:, :] = Fx
        data.Fu[:, :] = Fu
        data.Lu[:] = Ru.T @ wr
        data.Luu[:, :] = Ru.T @ ((self.scale * weights)[:, None] * Ru)
        data.Lxu[:, :] = Rx.T @ ((self.scale * weights)[:, None] * Ru)
