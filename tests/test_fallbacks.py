"""What the controller does when the hard constraints cannot all hold: the fixed relaxation order, and braking to
rest when no QP can be solved at all."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from app.config.controller import ControllerSettings
from app.control.constraints import BOUNDS, EQUALITY, INEQUALITY, ConstraintRows
from app.control.controller import RELAXATION_ORDER, HierarchicalController
from app.control.hierarchy import HardConstraints, StrictHierarchy
from app.control.kinematics import KinematicState
from app.control.qp import QP, QPBackend, QPSolution, make_backend
from app.control.tasks import TaskRows
from app.sim.kinematic import KinematicSimulation

DT = 0.01


class FailingBackend(QPBackend):
    name = "failing"

    def __init__(self):
        self.calls = 0

    def solve(self, qp: QP) -> QPSolution:
        self.calls += 1
        return QPSolution(None, False, "forced failure")


def centroidal_map(g1, q):
    return pin.computeCentroidalMap(g1.model, g1.model.createData(), q).copy()


def with_base_from_momentum(g1, q, v_joints):
    """`v` with the given joint velocities and the base velocity that keeps the centroidal momentum at zero."""
    Ag = centroidal_map(g1, q)
    v = np.zeros(g1.nv)
    v[6:] = v_joints
    v[:6] = -np.linalg.solve(Ag[:, :6], Ag[:, 6:] @ v_joints)
    return v


def make(g1, caps, **kw):
    return HierarchicalController(g1, caps, ControllerSettings(dt=DT, **kw))


# --- every QP fails: brake at a_max, momentum conserved -----------------------------------------------------------
def test_when_every_qp_fails_the_robot_brakes_to_rest_at_a_max(g1, g1_capsules):
    lim = g1.limits
    a_step = lim.a_max * DT
    ctrl = make(g1, g1_capsules)
    q = g1.q_d.copy()
    ctrl.reset(q)
    backend = FailingBackend()
    ctrl.hierarchy.backend = backend
    rng = np.random.default_rng(2)
    limits = ctrl.limits.rows(ctrl.state)
    lb, ub = limits.lb, limits.ub
    v_joints = np.clip(rng.uniform(-0.8, 0.8, g1.n), lb[6:], ub[6:])
    v_joints[3] = 0.63  # some joints at speeds that are not a multiple of a_max dt
    v_joints[20] = -0.77
    ctrl.v_prev = with_base_from_momentum(g1, q, v_joints)
    assert np.linalg.norm(centroidal_map(g1, q) @ ctrl.v_prev) < 1e-9

    n_max = math.ceil(np.max(np.abs(v_joints) / a_step)) + 1
    sim = KinematicSimulation(g1)
    v_prev = ctrl.v_prev.copy()
    speeds = [np.abs(v_prev[6:])]
    for _step in range(n_max):
        res = ctrl.step(q)
        v = res.v
        assert res.status == "qp_failed"
        assert np.all(np.isfinite(v))
        assert np.all(np.abs(v[6:] - v_prev[6:]) <= a_step + 1e-9)
        # braking at a_max: each joint loses exactly a_max dt of speed, or stops
        np.testing.assert_allclose(np.abs(v[6:]), np.maximum(np.abs(v_prev[6:]) - a_step, 0.0), atol=1e-12)
        assert np.all(np.sign(v[6:]) * np.sign(v_prev[6:]) >= 0)  # never reversing
        assert np.linalg.norm(centroidal_map(g1, q) @ v) < 1e-9
        assert ctrl.active_constraints() == ()
        speeds.append(np.abs(v[6:]))
        v_prev = v.copy()
        q, _ = sim.step(q, v, DT)
        if np.all(v == 0.0):
            break
    assert backend.calls > 0  # the failing back-end was the one asked
    assert np.all(v == 0.0), f"still moving after {n_max} steps: max |v_j| = {np.abs(v[6:]).max()}"
    speeds = np.array(speeds)
    assert np.all(np.diff(speeds, axis=0) <= 0.0)  # every joint's speed decreases monotonically
    assert np.all(np.diff(speeds.max(axis=1)) < 0.0)  # and the fastest one strictly, until rest
    assert len(speeds) - 1 >= math.ceil(np.max(np.abs(v_joints) / a_step))  # not stopped faster than a_max allows
    # once at rest, it stays at rest
    res = ctrl.step(q)
    assert res.status == "qp_failed" and np.all(res.v == 0.0)


# --- relaxation of the acceleration limits -----------------------------------------------------------------------
def braking_bound(g1, margin, i, xi=0.5):
    """The upper velocity bound of joint i at `margin` from its upper limit, from the definition: the speed that
    still stops at a_max (one step at u, then braking: u dt + u^2 / (2 a) = margin), capped by `xi margin / dt`."""
    a = g1.limits.a_max[i]
    u = a * (math.sqrt(DT * DT + 2.0 * margin / a) - DT)
    return min(u, xi * margin / DT, g1.limits.v_max[i])


def test_too_fast_toward_a_limit_relaxes_the_acceleration_limit_by_the_least_needed(g1, g1_capsules):
    lim = g1.limits
    a_step = lim.a_max * DT
    i = g1.joint_index("left_wrist_roll_joint")
    margin = 0.01
    q = g1.q_d.copy()
    q[7 + i] = lim.q_upper[i] - margin
    u = braking_bound(g1, margin, i)
    ctrl = make(g1, g1_capsules)
    ctrl.reset(q)
    v_joints = np.zeros(g1.n)
    v_joints[i] = u + 4.0 * a_step[i]  # far beyond what braking at a_max for one step can bring under u
    assert v_joints[i] <= lim.v_max[i]
    ctrl.v_prev = with_base_from_momentum(g1, q, v_joints)
    v_prev = ctrl.v_prev.copy()

    res = ctrl.step(q)
    v = res.v
    assert np.all(np.isfinite(v))
    assert res.status == "relaxed"
    assert res.relaxed == ("acceleration_limits",)
    # the least deceleration that meets the position bound: exactly on it, not stopped
    assert v[6 + i] == pytest.approx(u, abs=1e-9)
    assert v[6 + i] > 0.1
    # the other joints keep their acceleration limits, momentum and velocity limits hold
    others = np.arange(g1.n) != i
    assert np.all(np.abs(v[6:] - v_prev[6:])[others] <= a_step[others] + 1e-7)
    assert np.all(np.abs(v[6:]) <= lim.v_max + 1e-7)
    assert np.linalg.norm(centroidal_map(g1, q) @ v) < 1e-9
    assert "position:left_wrist_roll_joint" in ctrl.active_constraints()

    # From there on braking at a_max keeps up with the shrinking bound: no more relaxation, no crossing the limit.
    sim = KinematicSimulation(g1)
    v_prev = v.copy()
    q, _ = sim.step(q, v, DT)
    for _ in range(30):
        res = ctrl.step(q)
        assert res.status == "ok", res.relaxed
        assert np.all(np.abs(res.v[6:] - v_prev[6:]) <= a_step + 1e-7)
        q, _ = sim.step(q, res.v, DT)
        assert q[7 + i] <= lim.q_upper[i] + 1e-9
        v_prev = res.v.copy()


# --- relaxation of the damper rate, through the hierarchy directly --------------------------------------------------
def damper_problem(g1, h, h_max, v_prev_i=0.5, i=5):
    """Hard constraints at q_d with one damper row on joint i (`v_i <= h`) and joint i moving at `v_prev_i`, so
    that its acceleration box `[v_prev_i - a_max dt, v_prev_i + a_max dt]` lies above h."""
    lim = g1.limits
    state = KinematicState(g1)
    state.update(g1.q_d)
    nv = g1.nv
    G = np.zeros((1, nv))
    G[0, 6 + i] = 1.0
    lb = np.concatenate([np.full(6, -lim.base_v_max), -lim.v_max])
    ub = -lb
    v_prev = np.zeros(nv)
    v_prev[6 + i] = v_prev_i
    a_step = np.concatenate([np.full(6, np.inf), lim.a_max * DT])
    rows = [ConstraintRows(EQUALITY, A=state.Ag.copy(), b=np.zeros(6)), ConstraintRows(BOUNDS, lb=lb, ub=ub),
            ConstraintRows(BOUNDS, lb=v_prev - a_step, ub=v_prev + a_step, relaxation="acceleration_limits"),
            ConstraintRows(INEQUALITY, G=G, h=np.array([h]), h_max=np.array([h_max]),
                           relaxation="self_collision_rate")]
    J = np.zeros((g1.n, nv))
    J[:, 6:] = np.eye(g1.n)
    hold = TaskRows(J=J, target=np.zeros(g1.n), error=0.0, joint_selector=True)
    return rows, hold, v_prev


def test_rows_split_over_units_of_one_form_give_the_same_step(g1):
    """A constraint is one more unit in the list: inequality rows split over two units are stacked, bounds split
    over two are intersected, and the hierarchy solves the same problem as with one unit of each."""
    (eq, box, acc, damper), hold, v_prev = damper_problem(g1, h=0.0, h_max=1.0)
    nv = g1.nv
    half = np.arange(nv) < nv // 2
    box_a = ConstraintRows(BOUNDS, lb=np.where(half, box.lb, -np.inf), ub=np.where(half, box.ub, np.inf))
    box_b = ConstraintRows(BOUNDS, lb=np.where(half, -np.inf, box.lb), ub=np.where(half, np.inf, box.ub))
    G2 = np.zeros((1, nv))
    G2[0, 6 + 7] = 1.0
    second = ConstraintRows(INEQUALITY, G=G2, h=np.array([0.05]), h_max=np.array([1.0]),
                            relaxation="self_collision_rate")
    both = ConstraintRows(INEQUALITY, G=np.vstack([damper.G, G2]), h=np.r_[damper.h, 0.05],
                          h_max=np.r_[damper.h_max, 1.0], relaxation="self_collision_rate")
    hier = StrictHierarchy(nv, make_backend("daqp"))
    one = hier.solve(hold, None, 1e-3, [eq, box, acc, both], v_prev, 0.05)
    split = hier.solve(hold, None, 1e-3, [eq, box_a, acc, damper, box_b, second], v_prev, 0.05)
    assert one.relaxed == split.relaxed == ["self_collision_rate"]
    np.testing.assert_array_equal(split.v, one.v)
    np.testing.assert_array_equal(split.h, one.h)


@pytest.mark.parametrize("with_level2", [False, True])
def test_a_damper_the_joints_cannot_brake_for_relaxes_its_rate_only(g1, with_level2):
    """Damper `v_i <= 0` while v_i cannot drop below 0.4 this step; `h_max = 1` allows it: only the rate relaxes."""
    rows, hold, v_prev = damper_problem(g1, h=0.0, h_max=1.0)
    c = HardConstraints.of(rows)
    i = 5
    hier = StrictHierarchy(g1.nv, make_backend("daqp"))
    rng = np.random.default_rng(0)
    task2 = TaskRows(J=hold.J, target=rng.uniform(-0.5, 0.5, g1.n), error=0.0, joint_selector=True)
    res = hier.solve(hold, task2 if with_level2 else None, 1e-3, rows, v_prev, 0.05)
    v = res.v
    assert not res.failed
    assert res.relaxed == ["self_collision_rate"]
    assert np.all(np.isfinite(v))
    assert np.all(c.G @ v <= c.h_max + 1e-9)
    assert np.all(v[6:] >= c.lb_acc[6:] - 1e-9) and np.all(v[6:] <= c.ub_acc[6:] + 1e-9)
    assert np.all(v >= c.lb - 1e-9) and np.all(v <= c.ub + 1e-9)
    assert np.linalg.norm(c.A @ v) < 1e-9
    # the least rate relaxation: joint i brakes as hard as it may, to v_prev - a_max dt
    assert v[6 + i] == pytest.approx(v_prev[6 + i] - g1.limits.a_max[i] * DT, abs=1e-6)
    # the damper right-hand side in force is the relaxed one, and the solution meets it
    assert res.h is not None and res.h[0] == pytest.approx(v[6 + i], abs=1e-6)
    assert c.h[0] < res.h[0] <= c.h_max[0] + 1e-9


def test_a_damper_even_its_cap_cannot_meet_relaxes_the_acceleration_limits_next(g1):
    """`h_max = 0.3` below the 0.4 joint i can brake to: the damper rate is relaxed to its cap first, then the
    acceleration bound gets the least overshoot that reaches the cap. The safety distance itself never gives."""
    rows, hold, v_prev = damper_problem(g1, h=0.0, h_max=0.3)
    c = HardConstraints.of(rows)
    i = 5
    hier = StrictHierarchy(g1.nv, make_backend("daqp"))
    res = hier.solve(hold, None, 1e-3, rows, v_prev, 0.05)
    v = res.v
    assert not res.failed
    assert res.relaxed == list(RELAXATION_ORDER)
    assert np.all(np.isfinite(v))
    assert np.all(c.G @ v <= c.h_max + 1e-9)  # never past the speed that reaches d_s in one step
    assert np.linalg.norm(c.A @ v) < 1e-9
    others = np.arange(g1.n) != i
    assert np.all((v[6:] >= c.lb_acc[6:] - 1e-9)[others]) and np.all((v[6:] <= c.ub_acc[6:] + 1e-9)[others])
    # the least acceleration overshoot: joint i at the damper's cap (0.1 rad/s past a_max dt), no lower
    assert v[6 + i] == pytest.approx(c.h_max[0], abs=1e-4)
