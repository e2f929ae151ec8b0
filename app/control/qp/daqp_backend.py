"""Direct daqp call: box bounds first, then equalities (sense 5), then inequalities, in one constraint array."""

from __future__ import annotations

import daqp
import numpy as np

from app.control.qp import QP, QPBackend, QPSolution

_INF = 1e30
_EQUALITY = 5


class DaqpBackend(QPBackend):
    name = "daqp"

    def solve(self, qp: QP) -> QPSolution:
        n = len(qp.q)
        A = np.vstack([qp.A, qp.G]) if len(qp.G) else qp.A
        n_eq = len(qp.b)
        upper = np.concatenate([np.minimum(qp.ub, _INF), qp.b, qp.h])
        lower = np.concatenate([np.maximum(qp.lb, -_INF), qp.b, np.full(len(qp.h), -_INF)])
        sense = np.zeros(n + len(A), dtype=np.int32)
        sense[n : n + n_eq] = _EQUALITY
        x, _, exitflag, _ = daqp.solve(
            np.ascontiguousarray(qp.P), qp.q, np.ascontiguousarray(A), upper, lower, sense
        )
        if exitflag < 1:
            return QPSolution(None, False, f"daqp exitflag {exitflag}")
        return QPSolution(np.asarray(x), True, "optimal")
