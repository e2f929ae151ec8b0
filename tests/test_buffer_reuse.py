"""The control step's fast paths read and solve the same numbers as the plain ones: coal results read through
proxies made once, and the one-QP path written straight into daqp's arrays."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from app.config.controller import ControllerSettings
from app.control.controller import HierarchicalController
from app.control.kinematics import KinematicState
from app.control.qp import QP, QPBackend
from app.control.qp.daqp_backend import DaqpBackend


def random_q(robot, rng):
    return pin.randomConfiguration(robot.model, np.r_[-np.ones(7), robot.limits.q_lower],
                                   np.r_[np.ones(7), robot.limits.q_upper])


def test_distances_and_witness_points_follow_the_configuration(g1, g1_capsules):
    """Proxies made at construction read each new `computeDistances`, not the results they were made on."""
    caps = g1_capsules
    state = KinematicState(g1)
    rng = np.random.default_rng(20)
    for _ in range(3):
        state.update(random_q(g1, rng))
        d = caps.compute_distances(state.data)
        p_i, p_j, n = caps.witness(np.arange(len(caps.pairs)))
        results = caps.geometry_data.distanceResults  # fresh element reads
        np.testing.assert_array_equal(d, [r.min_distance for r in results])
        np.testing.assert_array_equal(p_i, [r.getNearestPoint1() for r in results])
        np.testing.assert_array_equal(p_j, [r.getNearestPoint2() for r in results])
        np.testing.assert_array_equal(n, [r.normal for r in results])
        some = np.flatnonzero(d < np.median(d))
        points, normals = caps.witness_stacked(some)
        np.testing.assert_array_equal(points, np.vstack([p_i[some], p_j[some]]))
        np.testing.assert_array_equal(normals, np.vstack([n[some], n[some]]))


def random_qp(rng, n=12, m_eq=2, m_in=7) -> QP:
    M = rng.normal(size=(n, n))
    x0 = rng.normal(size=n)
    A, G = rng.normal(size=(m_eq, n)), rng.normal(size=(m_in, n))
    return QP(M @ M.T + np.eye(n), rng.normal(size=n), A, A @ x0, G, G @ x0 + rng.uniform(0.0, 0.1, m_in),
              x0 - 1.0, x0 + 1.0)


def test_a_staged_qp_is_the_same_problem_as_a_copied_one():
    rng = np.random.default_rng(21)
    backend = DaqpBackend()
    for _ in range(5):
        plain = random_qp(rng)
        staged = backend.staged(len(plain.q), len(plain.b), len(plain.h))
        for name in ("A", "b", "G", "h", "lb", "ub"):
            getattr(staged, name)[...] = getattr(plain, name)
        staged.P, staged.q = plain.P, plain.q
        x_staged = backend.solve(staged).x
        x_plain = backend.solve(plain).x  # same shape: copied into the arrays the staged QP views
        np.testing.assert_array_equal(x_staged, x_plain)
        assert np.all(plain.G @ x_plain <= plain.h + 1e-9)


class CopyingDaqp(DaqpBackend):
    """daqp without staging: every QP is copied into its arrays."""

    staged = QPBackend.staged


def test_the_one_qp_path_gives_the_same_command_staged_or_copied(g1, g1_capsules):
    rng = np.random.default_rng(22)
    q0 = g1.q_d.copy()
    q0[7:] = np.clip(q0[7:] + rng.uniform(-0.2, 0.2, g1.n), g1.limits.q_lower, g1.limits.q_upper)
    runs = []
    for backend in (DaqpBackend(), CopyingDaqp()):
        ctrl = HierarchicalController(g1, g1_capsules, ControllerSettings())
        ctrl.hierarchy.backend = backend
        q = q0.copy()
        ctrl.reset(q)
        ctrl.set_orientation_target(ctrl.state.R_base @ pin.rpy.rpyToMatrix(0.3, -0.4, 1.2))
        vs = []
        for _ in range(60):
            v = ctrl.step(q).v
            vs.append(v)
            q = pin.integrate(g1.model, q, v * ctrl.settings.dt)
        runs.append(np.array(vs))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0]).max() > 1e-3  # it moved
