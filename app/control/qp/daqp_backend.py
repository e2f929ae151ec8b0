"""Direct daqp call: box bounds first, then equalities (sense 5), then inequalities, in one constraint array.

The arrays daqp wants are assembled in place into buffers kept per problem shape (or filled by the caller
through `staged`): the qpsolvers layer costs more than daqp's own solve on these 30-variable problems (see
`orbit-teleop bench`, "daqp-qpsolvers").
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
        self._staged: dict[tuple[int, int, int], QP] = {}

    def _buffers_for(self, n: int, m_eq: int, m_in: int):
        key = (n, m_eq, m_in)
        if key not in self._buffers:
            sense = np.zeros(n + m_eq + m_in, dtype=np.int32)
            sense[n : n + m_eq] = _EQUALITY
            lower = np.empty(n + m_eq + m_in)
            lower[n + m_eq :] = -_INF
            self._buffers[key] = (np.empty((m_eq + m_in, n)), np.empty(n + m_eq + m_in), lower, sense)
        return self._buffers[key]

    def staged(self, n: int, m_eq: int, m_in: int) -> QP:
        """Views of the arrays daqp reads: filling them is the whole assembly."""
        key = (n, m_eq, m_in)
        qp = self._staged.get(key)
        if qp is None:
            A, upper, lower, _ = self._buffers_for(n, m_eq, m_in)
            qp = self._staged[key] = QP(np.empty((n, n)), np.empty(n), A[:m_eq], upper[n : n + m_eq], A[m_eq:],
                                        upper[n + m_eq :], lower[:n], upper[:n])
        return qp

    def solve(self, qp: QP) -> QPSolution:
        n, m_eq, m_in = len(qp.q), len(qp.b), len(qp.h)
        A, upper, lower, sense = self._buffers_for(n, m_eq, m_in)
        if qp is not self._staged.get((n, m_eq, m_in)):
            A[:m_eq] = qp.A
            A[m_eq:] = qp.G
            upper[:n] = qp.ub
            upper[n : n + m_eq] = qp.b
            upper[n + m_eq :] = qp.h
            lower[:n] = qp.lb
        lower[n : n + m_eq] = qp.b
        np.minimum(upper, _INF, out=upper)  # np.clip, for a fraction of its call overhead
        np.maximum(upper, -_INF, out=upper)
        np.minimum(lower, _INF, out=lower)
        np.maximum(lower, -_INF, out=lower)
        x, _, exitflag, _ = daqp.solve(qp.P, qp.q, A, upper, lower, sense)
        if exitflag < 1:
            return QPSolution(None, False, f"daqp exitflag {exitflag}")
        x = np.asarray(x)
        if not np.isfinite(x).all():
            return QPSolution(None, False, "daqp: non-finite solution")
        return QPSolution(x, True, "optimal")
