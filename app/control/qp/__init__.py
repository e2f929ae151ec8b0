"""QP back-ends behind one small interface.

`QP` is `min 1/2 x^T P x + q^T x  s.t.  A x = b,  G x <= h,  lb <= x <= ub`. `make_backend(name)` gives:
- "daqp": a direct call to daqp's C solver (no qpsolvers conversion layer; the benchmark's fastest here);
- "piqp", "quadprog", "daqp-qpsolvers", ...: any qpsolvers back-end through its `Problem` API.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.config.errors import ConfigError


@dataclass
class QP:
    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    G: np.ndarray
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


@dataclass
class QPSolution:
    x: np.ndarray | None
    ok: bool
    status: str


class QPBackend:
    name = "abstract"

    def solve(self, qp: QP) -> QPSolution:
        raise NotImplementedError

    def staged(self, n: int, m_eq: int, m_in: int) -> QP:
        """A QP of this shape for the caller to fill in place (every array, then `P` and `q`) and pass to `solve`
        before any other call: a back-end may hand out views of its own arrays, so that `solve` copies nothing,
        and reuse them for the next QP of the same shape."""
        return QP(np.empty((n, n)), np.empty(n), np.empty((m_eq, n)), np.empty(m_eq), np.empty((m_in, n)),
                  np.empty(m_in), np.empty(n), np.empty(n))


def make_backend(name: str) -> QPBackend:
    """A back-end by name; an unknown or uninstalled one is a `ConfigError` on the `solver` key."""
    from app.control.qp.daqp_backend import DaqpBackend
    from app.control.qp.qpsolvers_backend import QpsolversBackend

    known = benchmark_backends()
    if name not in known:
        raise ConfigError("solver", f"unknown QP back-end {name!r} (installed: {', '.join(known)})")
    if name == "daqp":
        return DaqpBackend()
    return QpsolversBackend(name.removesuffix("-qpsolvers"))


def available_backends() -> list[str]:
    import qpsolvers

    names = ["daqp"] if "daqp" in qpsolvers.available_solvers else []
    return names + [s for s in qpsolvers.available_solvers if s in ("piqp", "quadprog", "proxqp", "osqp", "clarabel")]


def benchmark_backends() -> list[str]:
    """What `orbit-teleop bench` times by default: every back-end, and daqp through qpsolvers too (to show what
    the direct call saves)."""
    names = available_backends()
    return names + (["daqp-qpsolvers"] if "daqp" in names else [])
