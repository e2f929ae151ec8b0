"""The hierarchy's guarantees: hard constraints at every solution, level 2 never worsens level 1, rest at start."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.config.controller import ControllerSettings
from app.control.controller import HierarchicalController
from app.control.kinematics import KinematicState
from app.model.camera import project_points
from app.sim.kinematic import KinematicSimulation
from app.sim.world import board_corners

TOL = 1e-6


def make(g1, caps, mode="base_orientation", **kw):
    return HierarchicalController(g1, caps, ControllerSettings(**kw), mode)


def perturbed_q(g1, rng, scale):
    q = g1.q_d.copy()
    q[7:] = np.clip(q[7:] + rng.uniform(-scale, scale, g1.n), g1.limits.q_lower, g1.limits.q_upper)
    return q


def check_hard_constraints(ctrl, q, v, v_prev, relaxed=()):
    g1 = ctrl.robot
    lim = g1.limits
    state = KinematicState(g1)
    state.update(q)
    assert np.linalg.norm(state.Ag @ v) < 1e-9
    assert np.all(np.abs(v[6:]) <= lim.v_max + TOL)
    assert np.all(np.abs(v[6:] - v_prev[6:]) <= lim.a_max * ctrl.settings.dt + TOL)
    q_next = q[7:] + v[6:] * ctrl.settings.dt
    assert np.all(q_next <= np.maximum(lim.q_upper, q[7:]) + TOL)
    assert np.all(q_next >= np.minimum(lim.q_lower, q[7:]) - TOL)
    rows = ctrl.collision.rows(state)
    # A relaxed damper rate may exceed its bound, never the speed that reaches d_s within the step.
    assert np.all(rows.G @ v <= (rows.h_max if "self_collision_rate" in relaxed else rows.h) + TOL)


def test_at_rest_nothing_moves_until_a_target_changes(g1, g1_capsules):
    ctrl = make(g1, g1_capsules)
    ctrl.reset(g1.q_d)
    res = ctrl.step(g1.q_d)
    assert res.status == "ok"
    assert np.abs(res.v).max() < 1e-9


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000), yaw=st.floats(-3.0, 3.0), pitch=st.floats(-1.5, 1.5))
def test_every_hard_constraint_holds_at_the_solution(g1, g1_capsules, seed, yaw, pitch):
    rng = np.random.default_rng(seed)
    ctrl = make(g1, g1_capsules)
    q = perturbed_q(g1, rng, 0.6)
    ctrl.reset(q)
    limits = ctrl.limits.rows(ctrl.state)
    ctrl.v_prev[6:] = np.clip(rng.uniform(-0.5, 0.5, g1.n), limits.lb[6:], limits.ub[6:])  # moving, within limits
    v_prev = ctrl.v_prev.copy()
    ctrl.set_orientation_target(ctrl.state.R_base @ pin.rpy.rpyToMatrix(0.0, pitch, yaw))
    res = ctrl.step(q)
    assert res.status in ("ok", "relaxed")
    if "acceleration_limits" in res.relaxed:
        v_prev = res.v  # acceleration bounds were relaxed: check the others only
    check_hard_constraints(ctrl, q, res.v, v_prev, res.relaxed)


def test_level_two_never_worsens_level_one(g1, g1_capsules):
    """The full step's level-1 residual equals that of level 1 solved alone, under the same constraints."""
    rng = np.random.default_rng(7)
    state = KinematicState(g1)
    state.update(g1.q_d)
    board = board_corners(state.oMc, 1.5, 0.3)
    for _ in range(8):
        q = perturbed_q(g1, rng, 0.3)
        state.update(q)
        f = project_points(state.oMc, board, g1.camera)
        for mode, exact_first in (("base_orientation", True), ("base_orientation", False), ("visual_servoing", True)):
            ctrl = make(g1, g1_capsules, mode)
            ctrl.hierarchy.exact_first = exact_first
            ctrl.reset(q, f)
            if mode == "base_orientation":
                ctrl.set_orientation_target(state.R_base @ pin.rpy.rpyToMatrix(0.2, -0.3, 0.5))
            else:
                ctrl.set_feature_target(f.s + rng.uniform(-0.05, 0.05, f.s.shape))
            full = ctrl.step(q, f).v
            rows = ctrl.orientation.rows(ctrl.state) if mode == "base_orientation" else ctrl.visual.rows(ctrl.state, f)
            hard = [ctrl.momentum.rows(ctrl.state), ctrl.limits.rows(ctrl.state),
                    ctrl.acceleration.rows(ctrl.state, np.zeros(g1.nv)), ctrl.collision.rows(ctrl.state)]
            alone = ctrl.hierarchy.solve(rows, None, 0.0, hard, np.zeros(g1.nv), ctrl.settings.mu)
            r_alone = np.linalg.norm(rows.J @ alone.v - rows.target)
            r_full = np.linalg.norm(rows.J @ full - rows.target)
            assert r_full <= r_alone + 1e-7
            if not exact_first or mode == "visual_servoing":
                assert r_full > 1e-6  # the two-level path: damped level 1 leaves a residual, level 2 keeps it


def test_visual_servoing_holds_still_when_features_are_lost(g1, g1_capsules):
    ctrl = make(g1, g1_capsules, "visual_servoing")
    state = KinematicState(g1)
    state.update(g1.q_d)
    board = board_corners(state.oMc, 1.5, 0.3)
    f = project_points(state.oMc, board, g1.camera)
    ctrl.reset(g1.q_d, f)
    ctrl.set_feature_target(f.s + 0.05)
    sim = KinematicSimulation(g1)
    q = g1.q_d.copy()
    for _ in range(30):
        res = ctrl.step(q, f)
        q, _ = sim.step(q, res.v, 0.01)
        state.update(q)
        f = project_points(state.oMc, board, g1.camera)
    assert np.abs(res.v[6:]).max() > 0.02  # servoing
    f.visible[2] = False  # one marker lost
    speeds = []
    for _ in range(60):
        res = ctrl.step(q, f)
        assert res.status == "hold" and not res.features_visible
        speeds.append(np.abs(res.v[6:]).max())
        q, _ = sim.step(q, res.v, 0.01)
    assert speeds[-1] < 1e-9  # at rest
    assert np.all(np.diff(speeds) <= 1e-9)  # braking, never speeding up
    assert np.all(np.abs(np.diff(speeds)) <= g1.limits.a_max[0] * 0.01 + 1e-9)  # within a_max


def test_momentum_is_conserved_by_the_integrated_step(g1):
    rng = np.random.default_rng(5)
    sim = KinematicSimulation(g1)
    q = g1.q_d.copy()
    com0 = sim.com(q)
    for _ in range(200):
        v = np.zeros(g1.nv)
        v[6:] = rng.uniform(-2.0, 2.0, g1.n)
        q_next, _ = sim.step(q, v, 0.01)
        h = sim.integrated_momentum(q, q_next, 0.01)
        assert np.linalg.norm(h) < 1e-10
        q = q_next
    assert np.linalg.norm(sim.com(q) - com0) < 1e-6


@pytest.mark.parametrize("solver", ["piqp", "quadprog", "daqp-qpsolvers"])
def test_backends_agree_on_a_step(g1, g1_capsules, solver):
    rng = np.random.default_rng(11)
    q = perturbed_q(g1, rng, 0.4)
    results = []
    for name in ("daqp", solver):
        ctrl = make(g1, g1_capsules, solver=name)
        ctrl.reset(q)
        ctrl.set_orientation_target(ctrl.state.R_base @ pin.rpy.rpyToMatrix(0.3, 0.2, 0.8))
        results.append(ctrl.step(q).v)
    np.testing.assert_allclose(results[0], results[1], atol=1e-4)


def test_active_constraints_name_what_binds(g1, g1_capsules):
    """A joint pushed against its upper limit shows as `position:<joint>` once the step is taken."""
    ctrl = make(g1, g1_capsules)
    q = g1.q_d.copy()
    i = g1.joint_index("waist_yaw_joint")
    q[7 + i] = g1.limits.q_upper[i]
    ctrl.reset(q)
    assert ctrl.active_constraints() == ()
    ctrl.set_orientation_target(ctrl.state.R_base @ pin.rpy.rpyToMatrix(0.0, 0.0, -1.0))
    names = set()
    for _ in range(30):
        ctrl.step(q)
        names.update(ctrl.active_constraints())
    assert "position:waist_yaw_joint" in names
    assert all(n.split(":")[0] in ("position", "velocity", "acceleration", "collision") for n in names)


def test_bad_commands_are_refused_and_the_last_valid_target_kept(g1, g1_capsules):
    from app.config.errors import ConfigError, Refusal

    assert not issubclass(Refusal, ConfigError), "a run-time refusal is not bad input in a file"

    ctrl = make(g1, g1_capsules)
    ctrl.reset(g1.q_d)
    R_good = ctrl.state.R_base @ pin.rpy.rpyToMatrix(0.0, 0.0, 0.3)
    ctrl.set_orientation_target(R_good)
    for bad in (np.full((3, 3), np.nan), 2.0 * np.eye(3), np.diag([1.0, 1.0, -1.0]), np.eye(2)):
        with pytest.raises(Refusal, match="rotation matrix"):
            ctrl.set_orientation_target(bad)
    np.testing.assert_array_equal(ctrl.orientation.R_des, R_good)
    with pytest.raises(Refusal, match="lambda"):
        ctrl.set_gains(lambda_=float("nan"))
    with pytest.raises(Refusal, match="k_posture"):
        ctrl.set_gains(lambda_=2.0, k_posture=-1.0)
    assert ctrl.visual.lambda_ == ctrl.settings.lambda_  # nothing applied from a refused call
    with pytest.raises(Refusal, match="d_s"):
        ctrl.set_gains(d_s=ctrl.settings.d_activation)
    q_bad = g1.q_d.copy()
    q_bad[10] = np.inf
    with pytest.raises(Refusal, match="finite"):
        ctrl.step(q_bad)
    with pytest.raises(Refusal, match="mode"):
        ctrl.set_mode("dance", g1.q_d)
    res = ctrl.step(g1.q_d)
    assert res.status == "ok" and np.all(np.isfinite(res.v))


def test_gains_and_mode_take_effect_live(g1, g1_capsules):
    ctrl = make(g1, g1_capsules)
    ctrl.reset(g1.q_d)
    ctrl.set_orientation_target(ctrl.state.R_base @ pin.rpy.rpyToMatrix(0.0, 0.0, 0.5))
    slow = ctrl.step(g1.q_d).v.copy()
    ctrl.reset(g1.q_d)
    ctrl.set_orientation_target(ctrl.state.R_base @ pin.rpy.rpyToMatrix(0.0, 0.0, 0.5))
    ctrl.set_gains(k_orientation=3.0)
    fast = ctrl.step(g1.q_d).v
    assert abs(fast[5]) > abs(slow[5]) > 0.0  # base yaw rate grows with the gain
    state = KinematicState(g1)
    state.update(g1.q_d)
    f = project_points(state.oMc, board_corners(state.oMc, 1.5, 0.3), g1.camera)
    ctrl.set_mode("visual_servoing", g1.q_d, f)
    ctrl.v_prev[:] = 0.0
    res = ctrl.step(g1.q_d, f)
    assert ctrl.mode == "visual_servoing" and np.abs(res.v).max() < 1e-9  # target seeded: at rest


def test_kinematic_step_matches_a_finely_substepped_integration(g1):
    """The midpoint step against 50 sub-steps of the same joint path: the base ends where physics puts it."""
    sim = KinematicSimulation(g1)
    fine = KinematicSimulation(g1)
    q = q_fine = g1.q_d.copy()
    v = np.zeros(g1.nv)
    for k in range(100):
        v[6:] = 1.5 * np.sin(0.05 * k + np.arange(g1.n))  # a smooth joint motion at up to 1.5 rad/s
        q, _ = sim.step(q, v, 0.01)
        for _ in range(50):
            q_fine, _ = fine.step(q_fine, v, 0.01 / 50)
    np.testing.assert_allclose(q[7:], q_fine[7:], atol=1e-12)
    R, R_fine = pin.Quaternion(q[3:7]).matrix(), pin.Quaternion(q_fine[3:7]).matrix()
    assert np.degrees(np.linalg.norm(pin.log3(R.T @ R_fine))) < 1e-3  # Euler on the base: 0.075 deg
    assert np.linalg.norm(sim.com(q) - fine.com(q_fine)) < 1e-6
