"""Two-level strict-priority QP over `v`, with every hard constraint in both levels.

Level 1:  min ||J1 v - t1||^2 + eps1 ||v||^2   s.t. hard constraints
Level 2:  min ||J2 v - t2||^2 + eps2 ||v||^2   s.t. hard constraints, O1 v = O1 v1
where `O1` are the level-1 optimality rows (full row rank, e.g. `J_cam` for visual servoing), so level 2 cannot
degrade level 1. `eps1` is only there to make the level-1 Hessian positive definite.

Hard constraints: equalities `A v = b` (momentum), dampers `G v <= h` (self-collision), bounds from position
and velocity limits, and acceleration bounds. When level 1 is infeasible they are relaxed in this fixed order:

1. `acceleration_limits`: first the smallest per-joint widening of the acceleration bounds that meets the
   position/velocity bounds; if the QP still fails, the acceleration bounds are dropped (v = 0 is then feasible).
2. `self_collision`: each damper row gets a slack `s >= 0` (`G v <= h + s`) weighted `w_slack ||s||^2`.

Level 2 inherits the relaxed set, so it is feasible whenever level 1 is (v1 satisfies it); should it fail
numerically, v1 is used. If level 1 fails after every relaxation, the caller decelerates.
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
    lb: np.ndarray | None = None  # the bounds in force at the solution (after relaxation)
    ub: np.ndarray | None = None
    h: np.ndarray | None = None


class StrictHierarchy:
    """Solves both levels in the joint velocities `v_j`, with the base eliminated through the momentum rows.

    `A v = b` with an invertible base block `A_b` (the locked-inertia part of `Ag`) gives
    `v = N v_j + v_0`, `N = [-A_b^-1 A_j; I]`, `v_0 = [A_b^-1 b; 0]`: the momentum constraint then holds to
    machine precision by construction instead of to a solver tolerance, and each QP is smaller (n variables,
    no equality rows). The base velocity bounds become inequality rows.
    """

    def __init__(self, nv: int, backend: QPBackend, eps1: float = 1e-6, w_slack: float = 1e4):
        self.nv = nv
        self.n = nv - 6
        self.backend = backend
        self.eps1 = eps1
        self.w_slack = w_slack
        self._N = np.zeros((nv, nv - 6))
        self._N[6:] = np.eye(nv - 6)
        self._v0 = np.zeros(nv)
        self._no_eq = np.zeros((0, nv - 6))
        self._no_b = np.zeros(0)

    def _eliminate_base(self, c: HardConstraints) -> None:
        Ab, Aj = c.A[:, :6], c.A[:, 6:]
        self._N[:6] = -np.linalg.solve(Ab, Aj)
        self._v0[:6] = np.linalg.solve(Ab, c.b)

    def _reduce_task(self, task: TaskRows, eps: float):
        """`||J v - t||^2 + eps ||v||^2` in terms of v_j: Hessian and gradient."""
        N, v0 = self._N, self._v0
        JN = task.J @ N
        r = task.target - task.J @ v0
        P = JN.T @ JN + eps * (N.T @ N)
        q = -JN.T @ r + eps * (N.T @ v0)
        return P, q

    def solve(self, task1: TaskRows, task2: TaskRows | None, eps2: float, c: HardConstraints) -> HierarchyResult:
        relaxed: list[str] = []
        self._eliminate_base(c)
        N, v0 = self._N, self._v0
        # Base bounds lb_b <= N_b v_j + v0_b <= ub_b as rows, then the dampers G N v_j <= h - G v0.
        Nb = N[:6]
        G = np.vstack([Nb, -Nb, c.G @ N]) if len(c.G) else np.vstack([Nb, -Nb])
        h_base = np.concatenate([c.ub[:6] - v0[:6], v0[:6] - c.lb[:6]])
        h_coll = c.h - c.G @ v0 if len(c.G) else c.h
        P1, q1 = self._reduce_task(task1, self.eps1)

        lb_pv, ub_pv = c.lb[6:], c.ub[6:]
        lb = np.maximum(lb_pv, np.minimum(c.lb_acc[6:], ub_pv))
        ub = np.minimum(ub_pv, np.maximum(c.ub_acc[6:], lb_pv))
        if np.any(np.maximum(lb_pv, c.lb_acc[6:]) > np.minimum(ub_pv, c.ub_acc[6:])):
            relaxed.append("acceleration_limits")
        h = np.concatenate([h_base, h_coll])
        x1 = self._solve(P1, q1, self._no_eq, self._no_b, G, h, lb, ub)
        if x1 is None:
            if "acceleration_limits" not in relaxed:
                relaxed.append("acceleration_limits")
            lb, ub = lb_pv, ub_pv
            x1 = self._solve(P1, q1, self._no_eq, self._no_b, G, h, lb, ub)
        if x1 is None and len(c.h):
            relaxed.append("self_collision")
            x1, h = self._solve_slack(P1, q1, G, h, len(h_base), lb, ub)
        if x1 is None:
            return HierarchyResult(None, relaxed, level2_ok=False, failed=True)
        v1 = N @ x1 + v0
        full_lb = np.concatenate([c.lb[:6], lb])
        full_ub = np.concatenate([c.ub[:6], ub])
        result = HierarchyResult(v1, relaxed, lb=full_lb, ub=full_ub, h=h[len(h_base):] + c.G @ v0)
        if task2 is None:
            return result

        optimality = task1.optimality if task1.optimality is not None else task1.J
        ON = optimality @ N
        P2, q2 = self._reduce_task(task2, eps2)
        x2 = self._solve(P2, q2, ON, ON @ x1, G, h, lb, ub)
        if x2 is None:
            result.level2_ok = False
        else:
            result.v = N @ x2 + v0
        return result

    def _solve(self, P, q, A, b, G, h, lb, ub) -> np.ndarray | None:
        sol = self.backend.solve(QP(P, q, A, b, G, h, lb, ub))
        return sol.x if sol.ok else None

    def _solve_slack(self, P1, q1, G, h, n_fixed: int, lb, ub):
        """Level 1 with a slack on each damper row (rows after the first `n_fixed`): variables [v_j; s]."""
        n, k = self.n, len(h) - n_fixed
        P = np.zeros((n + k, n + k))
        P[:n, :n] = P1
        P[n:, n:] = self.w_slack * np.eye(k)
        q = np.concatenate([q1, np.zeros(k)])
        S = np.zeros((len(h), k))
        S[n_fixed:] = -np.eye(k)
        x = self._solve(P, q, np.zeros((0, n + k)), self._no_b, np.hstack([G, S]), h,
                        np.concatenate([lb, np.zeros(k)]), np.concatenate([ub, np.full(k, np.inf)]))
        if x is None:
            return None, h
        relaxed_h = h.copy()
        relaxed_h[n_fixed:] += np.maximum(x[n:], 0.0)
        return x[:n], relaxed_h
