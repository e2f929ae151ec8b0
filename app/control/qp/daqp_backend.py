"""Direct daqp call: box bounds first, then equalities (sense 5), then inequalities, in one constraint array.

The arrays daqp wants are assembled in place into buffers kept per problem shape: the qpsolvers layer costs
more than daqp's own solve on these 30-variable problems (see `orbit-teleop bench`, "daqp-qpsolvers").
"""

from __future__ import annotations

import daqp
import numpy as np

from app.control.qp import QP, QPBackend, QPSolution

_INF = 1e30
_EQUALITY = 5


class DaqpBackend(QPBackend):
    name = "daqp"

    def __init__(self):
        self._buffers: dict[tuple[int, int, int], tuple[np.ndarray, ...]] = {}

    def _buffers_for(self, n: int, m_eq: int, m_in: int):
        key = (n, m_eq, m_in)
        if key not in self._buffers:
            sense = np.zeros(n + m_eq + m_in, dtype=np.int32)
            sense[n : n + m_eq] = _EQUALITY
            self._buffers[key] = (np.empty((m_eq + m_in, n)), np.empty(n + m_eq + m_in),
                                  np.empty(n + m_eq + m_in), sense)
        return self._buffers[key]

    def solve(self, qp: QP) -> QPSolution:
        n, m_eq, m_in = len(qp.q), len(qp.b), len(qp.h)
        A, upper, lower, sense = self._buffers_for(n, m_eq, m_in)
        A[:m_eq] = qp.A
        A[m_eq:] = qp.G
        upper[:n] = qp.ub
        upper[n : n + m_eq] = qp.b
        upper[n + m_eq :] = qp.h
        lower[:n] = qp.lb
        lower[n : n + m_eq] = qp.b
        lower[n + m_eq :] = -_INF
        np.clip(upper, -_INF, _INF, out=upper)
        np.clip(lower, -_INF, _INF, out=lower)
        x, _, exitflag, _ = daqp.solve(qp.P, qp.q, A, upper, lower, sense)
        if exitflag < 1:
            return QPSolution(None, False, f"daqp exitflag {exitflag}")
        x = np.asarray(x)
        if not np.all(np.isfinite(x)):
            return QPSolution(None, False, "daqp: non-finite solution")
        return QPSolution(x, True, "optimal")
