"""Two-level strict-priority QP over `v`, with every hard constraint in both levels.

Level 1:  min ||J1 v - t1||^2 + eps1 ||v||^2 + mu  ||v_j - v_prev,j||^2   s.t. hard constraints
Level 2:  min ||J2 v - t2||^2 + eps2 ||v||^2 + mu2 ||v_j - v_prev,j||^2   s.t. hard constraints, O1 v = O1 v1
where `O1` are the level-1 optimality rows (full row rank, e.g. `J_cam` for visual servoing), so level 2 cannot
degrade level 1. `eps1` damps level 1 (damped least squares). `mu` and `mu2` keep joint velocities from
reversing from one step to the next when a level is pressed against its constraints (a stall on joint limits
and capsule pairs, where the QP's solution is nearly degenerate and would otherwise flip every step); they act
as a low-pass on the commanded velocity with a time constant of about `mu2` steps.

When the primary task has full row rank and can be met exactly under the hard constraints (orientation mode,
almost every step), the hierarchy is one QP: level 2 with `J1 v = t1` as an equality. It is tried first; if it
is infeasible, the two levels are solved in turn (there `eps1` and `mu` apply).

Hard constraints: a list of `ConstraintRows`, one per unit (constraints/): momentum `A v = b`, dampers `G v <= h`
(self-collision), bounds from position and velocity limits, and acceleration bounds. `v = 0` satisfies all but
the acceleration bounds and the dampers of pairs already closer than `d_s` (asked to separate), so a level-1 QP
can only be infeasible through those (typically a damper whose row turns faster than the joints can brake).
Relaxation, in this fixed order, each counted under the name its unit gives (`ConstraintRows.relaxation`):

0. the relaxable bounds (`acceleration_limits`), before solving: where a joint's acceleration interval misses its
   position/velocity interval, the smallest widening that meets it (closed form, per joint).
1. the relaxable inequalities (`self_collision_rate`): the damper rows get slacks `G v <= h + s`, `s >= 0`,
   weighted `w_slack ||s||^2` and capped at `h + s <= h_max`, the speed that would reach `d_s` in one step: the
   approach *rate* is relaxed, never the safety distance.
2. the relaxable bounds (`acceleration_limits`): every acceleration bound gets a slack too (`|v - v_prev| <=
   a_max dt + s`): the least overshoot that restores feasibility, the damper slacks then nearly free up to their
   caps.

Level 2 inherits the relaxed bounds (the level-1 slacks are added to the right-hand sides), so it is feasible
whenever level 1 is; should it fail numerically, v1 is used. If level 1 fails after every relaxation, the
caller decelerates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import lapack

from app.control.constraints.constraint_rows import EQUALITY, INEQUALITY, ConstraintRows
from app.control.qp import QP, QPBackend
from app.control.tasks.task_rows import TaskRows


def solve_small(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """`A^-1 B` for a small square A through LAPACK's gesv (a third of np.linalg.solve's call overhead)."""
    _, _, X, info = lapack.dgesv(A, B)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (gesv info {info})")
    return X


@dataclass
class HardConstraints:
    """A step's constraint rows as the hierarchy solves them: the equalities (`A v = b`) and the inequalities
    (`G v <= h`, up to `h_max` when relaxed) stacked; the hard bounds (`lb`, `ub`) and the relaxable ones
    (`lb_acc`, `ub_acc`) each intersected; the names each relaxation is counted under."""

    A: np.ndarray
    b: np.ndarray
    G: np.ndarray
    h: np.ndarray
    h_max: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    lb_acc: np.ndarray
    ub_acc: np.ndarray
    rate_relaxations: tuple[str, ...] = ()  # of the inequality units that may be relaxed
    bound_relaxations: tuple[str, ...] = ()  # of the relaxable bound units

    @classmethod
    def of(cls, rows: list[ConstraintRows]) -> HardConstraints:
        """From one `ConstraintRows` per unit. With one unit of a form, its arrays are used as they are."""
        eq, ineq, hard, soft = [], [], [], []
        for r in rows:
            (eq if r.kind == EQUALITY else ineq if r.kind == INEQUALITY else soft if r.relaxation else hard).append(r)
        if len(eq) == len(ineq) == len(hard) == len(soft) == 1:  # the controller's step: one unit of each form
            (e,), (i,), (box,), (acc,) = eq, ineq, hard, soft
            return cls(e.A, e.b, i.G, i.h, i.h_max if i.relaxation else i.h, box.lb, box.ub, acc.lb, acc.ub,
                       (i.relaxation,) if i.relaxation else (), (acc.relaxation,))
        if not eq:
            raise ValueError("the hierarchy eliminates the base through equality rows: there are none")
        A, b = _stacked([r.A for r in eq]), _stacked([r.b for r in eq])
        nv = A.shape[1]
        G = _stacked([r.G for r in ineq]) if ineq else np.zeros((0, nv))
        h = _stacked([r.h for r in ineq]) if ineq else np.zeros(0)
        h_max = _stacked([r.h_max if r.relaxation else r.h for r in ineq]) if ineq else np.zeros(0)
        lb, ub = _intersected(hard, nv)
        lb_acc, ub_acc = _intersected(soft, nv)
        return cls(A, b, G, h, h_max, lb, ub, lb_acc, ub_acc, _names(ineq), _names(soft))


def _stacked(arrays: list[np.ndarray]) -> np.ndarray:
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def _intersected(rows: list[ConstraintRows], nv: int) -> tuple[np.ndarray, np.ndarray]:
    if len(rows) == 1:
        return rows[0].lb, rows[0].ub
    if not rows:
        return np.full(nv, -np.inf), np.full(nv, np.inf)
    return np.maximum.reduce([r.lb for r in rows]), np.minimum.reduce([r.ub for r in rows])


def _names(rows: list[ConstraintRows]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(r.relaxation for r in rows if r.relaxation))


@dataclass
class HierarchyResult:
    v: np.ndarray | None
    relaxed: list[str] = field(default_factory=list)
    level2_ok: bool = True
    failed: bool = False
    lb: np.ndarray | None = None  # bounds on the joint velocities in force at the solution (after relaxation)
    ub: np.ndarray | None = None
    h: np.ndarray | None = None  # damper right-hand sides in force at the solution


@dataclass(slots=True)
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
    d_max: np.ndarray
    G: np.ndarray  # [F; D], the inequality rows of every attempt
    h: np.ndarray  # [f; d]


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
        self.exact_first = True  # the one-QP path for tasks that allow it (see `_exact_first`)
        self._N = np.zeros((nv, nv - 6))
        self._N[6:] = np.eye(nv - 6)
        self._v0 = np.zeros(nv)
        self._at_rest = True  # b = 0 in the last `_eliminate_base`, hence v0 = 0
        self._works: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._eye = np.eye(nv - 6)

    def _work(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """`[F; D]` and `[f; d]` for k damper rows, allocated once per k: they live only within one `solve`."""
        work = self._works.get(k)
        if work is None:
            work = self._works[k] = (np.empty((12 + k, self.n)), np.empty(12 + k))
        return work

    def _eliminate_base(self, c: HardConstraints) -> None:
        """`N`, `v0` and `N^T N` from this step's momentum rows."""
        Nb, v0 = self._N[:6], self._v0
        self._at_rest = not np.count_nonzero(c.b)  # np.any costs several times more on 6 numbers
        if self._at_rest:  # the usual case: v0 = 0, so every product with it is skipped
            np.negative(solve_small(c.A[:, :6], c.A[:, 6:]), out=Nb)
            v0[:6] = 0.0
        else:
            X = solve_small(c.A[:, :6], np.column_stack([c.A[:, 6:], c.b]))
            Nb[:] = -X[:, :-1]
            v0[:6] = X[:, -1]
        self._NtN = Nb.T @ Nb + self._eye

    def _inequalities(self, c: HardConstraints, G: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Writes the inequality rows of every attempt, `[F; D] x <= [f; d]` (base bounds, then dampers), into
        `G` and `h`; returns `d` and `d_max`."""
        Nb, v0 = self._N[:6], self._v0
        G[:6] = Nb
        np.negative(Nb, out=G[6:12])
        np.matmul(c.G, self._N, out=G[12:])
        if self._at_rest:
            h[:6] = c.ub[:6]
            np.negative(c.lb[:6], out=h[6:12])
            d, d_max = c.h, c.h_max
        else:
            h[:6] = c.ub[:6] - v0[:6]
            h[6:12] = v0[:6] - c.lb[:6]
            Gv0 = c.G @ v0
            d, d_max = c.h - Gv0, c.h_max - Gv0
        h[12:] = d
        return d, d_max

    def _reduced(self, c: HardConstraints) -> _Reduced:
        G, h = self._work(len(c.h))
        d, d_max = self._inequalities(c, G, h)
        return _Reduced(c.lb[6:], c.ub[6:], G[:12], h[:12], c.lb_acc[6:], c.ub_acc[6:], G[12:], d, d_max, G, h)

    def _v(self, x: np.ndarray) -> np.ndarray:
        """`v = N x + v0`."""
        return self._N @ x if self._at_rest else self._N @ x + self._v0

    def _reduce_task(self, task: TaskRows, eps: float):
        """`||J v - t||^2 + eps ||v||^2` in terms of v_j: Hessian and gradient."""
        N, v0 = self._N, self._v0
        if task.joint_selector:  # J = [0 I]: J N = I and J v0 = 0
            P = self._eye + eps * self._NtN
            return P, (-task.target if self._at_rest else -task.target + eps * (N[:6].T @ v0[:6]))
        JN = task.J @ N
        if self._at_rest:
            return JN.T @ JN + eps * self._NtN, -JN.T @ task.target
        r = task.target - task.J @ v0
        P = JN.T @ JN + eps * self._NtN
        q = -JN.T @ r + eps * (N[:6].T @ v0[:6])
        return P, q

    def _level2_cost(self, task2: TaskRows, eps2: float, v_prev, mu2: float):
        P2, q2 = self._reduce_task(task2, eps2)
        if mu2 > 0.0 and v_prev is not None:
            P2 += mu2 * self._eye
            q2 = q2 - mu2 * v_prev[6:]
        return P2, q2

    def solve(
        self,
        task1: TaskRows,
        task2: TaskRows | None,
        eps2: float,
        constraints: list[ConstraintRows],
        v_prev: np.ndarray | None = None,
        mu: float = 0.0,
        mu2: float = 0.0,
    ) -> HierarchyResult:
        """Both levels under `constraints`, one `ConstraintRows` per unit (see `HardConstraints.of`)."""
        c = HardConstraints.of(constraints)
        self._eliminate_base(c)
        if task2 is not None and task1.exact_first and self.exact_first:
            result = self._exact_first(task1, task2, eps2, c, v_prev, mu2)
            if result is not None:
                return result
        red = self._reduced(c)
        relaxed: list[str] = []

        # Attempt 1: all hard. Attempt 2: damper rates relaxed. Attempt 3: acceleration bounds too.
        lb, ub, missed = self._box(red.lb, red.ub, red.la, red.ua)
        if missed:
            relaxed.extend(c.bound_relaxations)
        d_used = red.d
        P1, q1 = self._reduce_task(task1, self.eps1)
        if mu > 0.0 and v_prev is not None:
            P1 = P1 + mu * self._eye
            q1 = q1 - mu * v_prev[6:]
        x1 = self._solve(P1, q1, None, None, red.G, red.h, lb, ub)
        if x1 is None and len(red.d) and c.rate_relaxations:
            relaxed.extend(c.rate_relaxations)
            x1, _, _, d_used = self._solve_slack(P1, q1, red, lb, ub, soften_acc=False)
        if x1 is None:
            relaxed.extend(name for name in c.bound_relaxations if name not in relaxed)
            x1, la, ua, d_used = self._solve_slack(P1, q1, red, red.lb, red.ub, soften_acc=True)
            if x1 is not None:
                lb, ub = np.maximum(red.lb, la), np.minimum(red.ub, ua)
        if x1 is None:
            return HierarchyResult(None, relaxed, level2_ok=False, failed=True)

        N = self._N
        result = HierarchyResult(
            self._v(x1),
            relaxed,
            lb=lb,
            ub=ub,
            h=d_used + (c.h - red.d),
        )
        if task2 is None:
            return result
        optimality = task1.optimality if task1.optimality is not None else task1.J
        ON = optimality @ N
        P2, q2 = self._level2_cost(task2, eps2, v_prev, mu2)
        h2 = red.h if d_used is red.d else np.concatenate([red.f, d_used])
        x2 = self._solve(P2, q2, ON, ON @ x1, red.G, h2, np.minimum(lb, x1), np.maximum(ub, x1))
        if x2 is None:
            result.level2_ok = False
        else:
            result.v = self._v(x2)
        return result

    def _solve(self, P, q, A, b, G, h, lb, ub) -> np.ndarray | None:
        n = len(q)
        if A is None:
            A, b = np.zeros((0, n)), np.zeros(0)
        sol = self.backend.solve(QP(P, q, A, b, G, h, lb, ub))
        return sol.x if sol.ok else None

    def _exact_first(self, task1: TaskRows, task2: TaskRows, eps2: float, c: HardConstraints, v_prev, mu2):
        """When the primary task can be met exactly under the hard constraints, the strict hierarchy is one QP:
        level 2 with `J1 v = t1` as an equality. None where the acceleration bounds miss the box or the QP is
        infeasible: the two levels are then solved in turn. The QP is written straight into the back-end's
        arrays (`QPBackend.staged`): on this path, taken at almost every step, assembling it is most of the cost.
        """
        qp = self.backend.staged(self.n, len(task1.target), 12 + len(c.h))
        _, _, missed = self._box(c.lb[6:], c.ub[6:], c.lb_acc[6:], c.ub_acc[6:], qp.lb, qp.ub)
        if missed:
            return None
        self._inequalities(c, qp.G, qp.h)
        np.matmul(task1.J, self._N, out=qp.A)
        if self._at_rest:
            qp.b[:] = task1.target
        else:
            np.subtract(task1.target, task1.J @ self._v0, out=qp.b)
        qp.P, qp.q = self._level2_cost(task2, eps2, v_prev, mu2)
        sol = self.backend.solve(qp)
        if not sol.ok:
            return None
        return HierarchyResult(self._v(sol.x), [], lb=qp.lb.copy(), ub=qp.ub.copy(), h=c.h)

    @staticmethod
    def _box(lb, ub, la, ua, out_lb=None, out_ub=None) -> tuple[np.ndarray, np.ndarray, bool]:
        """Acceleration bounds `[la, ua]` intersected with the position/velocity box `[lb, ub]` (into `out_lb`,
        `out_ub` if given); where they miss it, the smallest widening of the acceleration bound that meets it.
        The third value says whether they miss it anywhere."""
        lo = np.maximum(lb, np.minimum(la, ub), out=out_lb)
        hi = np.minimum(ub, np.maximum(ua, lb), out=out_ub)
        return lo, hi, bool(np.count_nonzero(np.maximum(lb, la) > np.minimum(ub, ua)))

    def _solve_slack(self, P1, q1, red: _Reduced, lb, ub, soften_acc: bool):
        """Level 1 over [x; s]: a slack per damper row (capped so that `h + s <= h_max`) and, if `soften_acc`,
        one per joint on its acceleration bounds (then `lb`, `ub` are the position/velocity box).

        Returns x, the acceleration bounds and the damper right-hand sides in force (x None on failure).
        """
        n, k = self.n, len(red.d)
        m_acc = n if soften_acc else 0
        m = m_acc + k
        P = np.zeros((n + m, n + m))
        P[:n, :n] = P1
        P[n:, n:] = self.w_slack * np.eye(m)
        if soften_acc:  # the damper rates are already relaxed: use their slack up to its cap before overshooting
            P[n + m_acc :, n + m_acc :] *= 1e-6
        q = np.concatenate([q1, np.zeros(m)])
        blocks = [np.hstack([red.F, np.zeros((len(red.f), m))])]
        rhs = [red.f]
        if soften_acc:
            S = np.zeros((2 * n, m))
            S[:n, :n] = -self._eye
            S[n:, :n] = -self._eye
            blocks.append(np.hstack([np.vstack([self._eye, -self._eye]), S]))
            rhs += [red.ua, -red.la]
        S = np.zeros((k, m))
        S[:, m_acc:] = -np.eye(k)
        blocks.append(np.hstack([red.D, S]))
        rhs.append(red.d)
        slack_cap = np.maximum(red.d_max - red.d, 0.0)
        x = self._solve(P, q, None, None, np.vstack(blocks), np.concatenate(rhs),
                        np.concatenate([lb, np.zeros(m)]),
                        np.concatenate([ub, np.full(m_acc, np.inf), slack_cap]))
        if x is None:
            return None, red.la, red.ua, red.d
        s = np.maximum(x[n:], 0.0)
        s_acc = s[:m_acc] if soften_acc else np.zeros(n)
        return x[:n], red.la - s_acc, red.ua + s_acc, red.d + s[m_acc:]
