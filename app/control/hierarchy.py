"""Two-level strict-priority QP over `v`, with every hard constraint in both levels.

Level 1:  min ||J1 v - t1||^2 + eps1 ||v||^2   s.t. hard constraints
Level 2:  min ||J2 v - t2||^2 + eps2 ||v||^2   s.t. hard constraints, O1 v = O1 v1
where `O1` are the level-1 optimality rows (full row rank, e.g. `J_cam` for visual servoing), so level 2 cannot
degrade level 1. `eps1` damps level 1 (damped least squares).

Hard constraints: momentum `A v = b`, dampers `G v <= h` (self-collision), bounds from position and velocity
limits, and acceleration bounds. `v = 0` satisfies all but the acceleration bounds, so a level-1 QP can only be
infeasible through them and the way they combine with the rest. Relaxation, in this fixed order:

1. `acceleration_limits`: where a joint's acceleration interval misses its position/velocity interval, the
   smallest widening that meets it (closed form, per joint). If the QP is still infeasible, every acceleration
   bound gets a slack `s >= 0` (`|v - v_prev| <= a_max dt + s`), weighted `w_slack ||s||^2`: the least
   acceleration overshoot that restores feasibility.
2. `self_collision`: each damper row gets a slack as well (`G v <= h + s`).

Level 2 inherits the relaxed bounds (the level-1 slacks are added to the right-hand sides), so it is feasible
whenever level 1 is; should it fail numerically, v1 is used. If level 1 fails after every relaxation, the
caller decelerates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.control.qp import QP, QPBackend
from app.control.tasks import TaskRows

RELAXATION_ORDER = ("acceleration_limits", "self_collision")


@dataclass
class HardConstraints:
    A: np.ndarray
    b: np.ndarray
    G: np.ndarray
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    lb_acc: np.ndarray
    ub_acc: np.ndarray


@dataclass
class HierarchyResult:
    v: np.ndarray | None
    relaxed: list[str] = field(default_factory=list)
    level2_ok: bool = True
    failed: bool = False
    lb: np.ndarray | None = None  # bounds on v in force at the solution (after relaxation)
    ub: np.ndarray | None = None
    h: np.ndarray | None = None  # damper right-hand sides in force at the solution


@dataclass
class _Reduced:
    """The hard constraints in the joint velocities: box `lb <= x <= ub`, fixed rows `F x <= f` (base bounds),
    acceleration rows `x <= ua`, `-x <= -la`, and damper rows `D x <= d`."""

    lb: np.ndarray
    ub: np.ndarray
    F: np.ndarray
    f: np.ndarray
    la: np.ndarray
    ua: np.ndarray
    D: np.ndarray
    d: np.ndarray


class StrictHierarchy:
    """Solves both levels in the joint velocities `v_j`, with the base eliminated through the momentum rows.

    `A v = b` with an invertible base block `A_b` (the locked-inertia part of `Ag`) gives
    `v = N v_j + v_0`, `N = [-A_b^-1 A_j; I]`, `v_0 = [A_b^-1 b; 0]`: the momentum constraint then holds to
    machine precision by construction instead of to a solver tolerance, and each QP is smaller (n variables,
    no equality rows). The base velocity bounds become inequality rows.
    """

    def __init__(self, nv: int, backend: QPBackend, eps1: float = 1e-4, w_slack: float = 1e4):
        self.nv = nv
        self.n = nv - 6
        self.backend = backend
        self.eps1 = eps1
        self.w_slack = w_slack
        self._N = np.zeros((nv, nv - 6))
        self._N[6:] = np.eye(nv - 6)
        self._v0 = np.zeros(nv)
        self._eye = np.eye(nv - 6)

    def _eliminate_base(self, c: HardConstraints) -> _Reduced:
        Ab, Aj = c.A[:, :6], c.A[:, 6:]
        self._N[:6] = -np.linalg.solve(Ab, Aj)
        self._v0[:6] = np.linalg.solve(Ab, c.b)
        N, v0 = self._N, self._v0
        Nb = N[:6]
        return _Reduced(
            lb=c.lb[6:],
            ub=c.ub[6:],
            F=np.vstack([Nb, -Nb]),
            f=np.concatenate([c.ub[:6] - v0[:6], v0[:6] - c.lb[:6]]),
            la=c.lb_acc[6:],
            ua=c.ub_acc[6:],
            D=c.G @ N,
            d=c.h - c.G @ v0,
        )

    def _reduce_task(self, task: TaskRows, eps: float):
        """`||J v - t||^2 + eps ||v||^2` in terms of v_j: Hessian and gradient."""
        N, v0 = self._N, self._v0
        JN = task.J @ N
        r = task.target - task.J @ v0
        P = JN.T @ JN + eps * (N.T @ N)
        q = -JN.T @ r + eps * (N.T @ v0)
        return P, q

    def solve(self, task1: TaskRows, task2: TaskRows | None, eps2: float, c: HardConstraints) -> HierarchyResult:
        red = self._eliminate_base(c)
        P1, q1 = self._reduce_task(task1, self.eps1)
        relaxed: list[str] = []

        # Attempt 1: the acceleration bounds intersected with the position/velocity box, all hard.
        lb = np.maximum(red.lb, np.minimum(red.la, red.ub))
        ub = np.minimum(red.ub, np.maximum(red.ua, red.lb))
        if np.any(np.maximum(red.lb, red.la) > np.minimum(red.ub, red.ua)):
            relaxed.append("acceleration_limits")
        G = np.vstack([red.F, red.D])
        h = np.concatenate([red.f, red.d])
        x1 = self._solve(P1, q1, None, None, G, h, lb, ub)
        d_used = red.d
        if x1 is None:
            # Attempt 2: slack on the acceleration bounds; attempt 3: on the dampers too.
            if "acceleration_limits" not in relaxed:
                relaxed.append("acceleration_limits")
            lb, ub = red.lb, red.ub
            x1, la, ua, d_used = self._solve_slack(P1, q1, red, soften_dampers=False)
            if x1 is None and len(red.d):
                relaxed.append("self_collision")
                x1, la, ua, d_used = self._solve_slack(P1, q1, red, soften_dampers=True)
            if x1 is not None:
                lb, ub = np.maximum(red.lb, la), np.minimum(red.ub, ua)
        if x1 is None:
            return HierarchyResult(None, relaxed, level2_ok=False, failed=True)

        N, v0 = self._N, self._v0
        result = HierarchyResult(
            N @ x1 + v0,
            relaxed,
            lb=np.concatenate([c.lb[:6], lb]),
            ub=np.concatenate([c.ub[:6], ub]),
            h=d_used + c.G @ v0,
        )
        if task2 is None:
            return result
        optimality = task1.optimality if task1.optimality is not None else task1.J
        ON = optimality @ N
        P2, q2 = self._reduce_task(task2, eps2)
        G2 = np.vstack([red.F, red.D])
        h2 = np.concatenate([red.f, d_used])
        x2 = self._solve(P2, q2, ON, ON @ x1, G2, h2, np.minimum(lb, x1), np.maximum(ub, x1))
        if x2 is None:
            result.level2_ok = False
        else:
            result.v = N @ x2 + v0
        return result

    def _solve(self, P, q, A, b, G, h, lb, ub) -> np.ndarray | None:
        n = len(q)
        if A is None:
            A, b = np.zeros((0, n)), np.zeros(0)
        sol = self.backend.solve(QP(P, q, A, b, G, h, lb, ub))
        return sol.x if sol.ok else None

    def _solve_slack(self, P1, q1, red: _Reduced, soften_dampers: bool):
        """Level 1 over [x; s]: one slack per acceleration bound (and per damper row if `soften_dampers`).

        Returns x and the relaxed acceleration bounds and damper right-hand sides (None, ... on failure).
        """
        n, k = self.n, (len(red.d) if soften_dampers else 0)
        m = n + k
        P = np.zeros((n + m, n + m))
        P[:n, :n] = P1
        P[n:, n:] = self.w_slack * np.eye(m)
        q = np.concatenate([q1, np.zeros(m)])
        S_acc = np.zeros((2 * n, m))
        S_acc[:n, :n] = -self._eye
        S_acc[n:, :n] = -self._eye
        S_damp = np.zeros((len(red.d), m))
        if k:
            S_damp[:, n:] = -np.eye(k)
        G = np.vstack([
            np.hstack([red.F, np.zeros((len(red.f), m))]),
            np.hstack([np.vstack([self._eye, -self._eye]), S_acc]),
            np.hstack([red.D, S_damp]),
        ])
        h = np.concatenate([red.f, red.ua, -red.la, red.d])
        lb = np.concatenate([red.lb, np.zeros(m)])
        ub = np.concatenate([red.ub, np.full(m, np.inf)])
        x = self._solve(P, q, None, None, G, h, lb, ub)
        if x is None:
            return None, red.la, red.ua, red.d
        s = np.maximum(x[n:], 0.0)
        d = red.d + s[n:] if k else red.d
        return x[:n], red.la - s[:n], red.ua + s[:n], d
