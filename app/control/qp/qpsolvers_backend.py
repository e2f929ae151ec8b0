"""Any qpsolvers back-end through its `Problem` API (dense)."""

from __future__ import annotations

import numpy as np
import qpsolvers

from app.control.qp import QP, QPBackend, QPSolution


class QpsolversBackend(QPBackend):
    def __init__(self, solver: str):
        if solver not in qpsolvers.available_solvers:
            known = ", ".join(qpsolvers.available_solvers)
            raise ValueError(f"QP solver {solver!r} is not installed (available: {known})")
        self.solver = solver
        self.name = solver

    def solve(self, qp: QP) -> QPSolution:
        lb = np.where(np.isfinite(qp.lb), qp.lb, -1e20)
        ub = np.where(np.isfinite(qp.ub), qp.ub, 1e20)
        problem = qpsolvers.Problem(
            qp.P, qp.q, qp.G if len(qp.G) else None, qp.h if len(qp.h) else None, qp.A, qp.b, lb, ub
        )
        try:
            solution = qpsolvers.solve_problem(problem, solver=self.solver)
        except Exception as e:  # back-ends raise their own types on numerical trouble
            return QPSolution(None, False, f"{self.solver}: {type(e).__name__}: {e}")
        if not solution.found or solution.x is None or not np.all(np.isfinite(solution.x)):
            return QPSolution(None, False, f"{self.solver}: not solved")
        return QPSolution(solution.x, True, "optimal")
