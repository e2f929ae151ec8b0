"""The planner (issue 20, phase 1): derivatives against finite differences, momentum, limits and distances of a
plan, a changed target re-plans, the tracker's fallback, and a short closed loop under the QP."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from app.config.controller import PlannerSettings
from app.config.errors import ConfigError
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.model.robot_model import RobotModel
from app.planner.kinematics import ReducedKinematics
from app.planner.planner import Planner, planned_joints
from app.planner.tracker import PlanTracker

# A short horizon keeps the Python model's solves to a second or two.
SHORT = PlannerSettings(knot_dt=0.1, horizon_s=1.5, max_iterations=25, warm_iterations=4, model="python")


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def capsules(robot):
    return CapsuleSet(robot.model, robot.config.capsules, non_adjacent_pairs(robot))


@pytest.fixture(scope="module")
def planner(robot, capsules):
    return Planner(robot, capsules, SHORT)


def _fd(f, x, eps=1e-6):
    return np.array([(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(len(x))]).T


def _random_state(robot, P, rng):
    theta = robot.q_d[7 + P] + 0.15 * rng.standard_normal(len(P))
    return np.concatenate([0.6 * rng.standard_normal(3), theta, rng.standard_normal(len(P))])


def test_kinematics_derivatives_match_finite_differences(robot, capsules):
    P = planned_joints(robot)
    kin = ReducedKinematics(robot, capsules, P)
    rng = np.random.default_rng(3)
    theta = robot.q_d[7 + P] + 0.2 * rng.standard_normal(len(P))
    w = rng.standard_normal(len(P))
    _, d_theta, d_w = kin.omega_derivatives(theta, w)
    assert np.abs(_fd(lambda x: kin.omega(x, w), theta) - d_theta).max() < 1e-7
    assert np.abs(_fd(lambda x: kin.omega(theta, x), w) - d_w).max() < 1e-7
    _, J = kin.distance_derivatives(theta)
    assert np.abs(_fd(kin.distances, theta) - J).max() < 1e-6


def test_action_model_derivatives_match_finite_differences(planner, robot):
    mdl = planner.running[0]
    rng = np.random.default_rng(4)
    planner._set_goal(np.eye(3), pin.exp3(np.array([0.3, 1.4, -0.2])))
    x = _random_state(robot, planner.planned, rng)
    x[3:3 + mdl.m] = np.clip(x[3:3 + mdl.m], mdl.b.q_lower - 0.05, mdl.b.q_upper + 0.05)
    u = rng.standard_normal(mdl.m)
    Fx, Fu = mdl.step_derivatives(x, u)
    assert np.abs(_fd(lambda y: mdl.step(y, u), x) - Fx).max() < 1e-6
    assert np.abs(_fd(lambda y: mdl.step(x, y), u) - Fu).max() < 1e-6
    Rx, Ru = mdl.residual_jacobians(x, u)
    assert np.abs(_fd(lambda y: mdl.residuals(y, u)[0], x) - Rx).max() < 1e-6
    assert np.abs(_fd(lambda y: mdl.residuals(x, y)[0], u) - Ru).max() < 1e-6


def _fine_turn(robot, plan, substeps=8):
    """The base rotation along the plan's joint path, integrated finely from `A(q) v = 0` (midpoint rule), and the
    largest momentum `|Ag [v_b; v_j]|` met on the way."""
    m, d = robot.model, robot.model.createData()
    q = robot.q_d.copy()
    q[7:] = plan.q_held
    R = plan.attitudes[0].copy()
    h = plan.knot_dt / substeps
    worst = 0.0
    for k in range(len(plan.us)):
        for j in range(substeps):
            t = plan.t0 + k * plan.knot_dt + (j + 0.5) * h
            q_ref, v_ref = plan.reference(t)
            q[7:] = q_ref
            Ag = pin.computeCentroidalMap(m, d, q)
            vb = -np.linalg.solve(Ag[:, :6], Ag[:, 6:] @ v_ref)
            worst = max(worst, float(np.linalg.norm(Ag @ np.concatenate([vb, v_ref]))))
            R = R @ pin.exp3(vb[3:] * h)
    return R, worst


def test_plan_turns_by_momentum_alone_within_the_limits(planner, robot):
    goal = pin.exp3(np.radians(60.0) * np.array([0.0, 0.0, 1.0]))
    plan = planner.plan(robot.q_d, np.zeros(robot.nv), goal)
    assert plan.status != "failed"
    assert plan.errors[-1] < 0.5 * plan.errors[0]  # it turns toward the goal
    R_fine, momentum = _fine_turn(robot, plan)
    assert momentum <= 1e-6
    # The plan's predicted attitude is the one its joint path produces with zero momentum (midpoint per knot).
    assert np.degrees(np.linalg.norm(pin.log3(R_fine.T @ plan.attitudes[-1]))) < 0.5
    b, m = planner.bounds, plan.m
    theta, w = plan.xs[:, 3:3 + m], plan.xs[:, 3 + m:]
    tol = 1e-2  # rad: the plan holds ranges as costs (a few mrad beyond), the tracking QP holds them hard
    assert np.all(theta >= b.q_lower - tol) and np.all(theta <= b.q_upper + tol)
    assert np.all(np.abs(w) <= robot.limits.v_max[plan.planned] + 1e-3)
    assert np.all(np.abs(plan.us) <= robot.limits.a_max[plan.planned] + 1e-9)
    assert plan.min_distance >= 0.03 - 0.005


def test_changed_target_replans(planner, robot):
    first = planner.plan(robot.q_d, np.zeros(robot.nv), pin.exp3(np.radians(50.0) * np.array([1.0, 0.0, 0.0])))
    other = pin.exp3(np.radians(50.0) * np.array([0.0, -1.0, 0.0]))
    second = planner.plan(robot.q_d, np.zeros(robot.nv), other, warm=first)
    assert np.allclose(second.R_goal, other)
    assert second.errors[-1] < 0.5 * second.errors[0]
    assert not np.allclose(first.xs, second.xs)
    assert np.linalg.norm(pin.log3(other.T @ second.attitudes[-1])) < np.linalg.norm(
        pin.log3(other.T @ first.attitudes[-1]))


def test_tracker_keeps_a_plan_then_falls_back(planner, robot):
    plan = planner.plan(robot.q_d, np.zeros(robot.nv), pin.exp3(np.array([0.0, 0.5, 0.0])))
    tracker = PlanTracker(dataclasses.replace(SHORT, max_plan_age=2), 0.01)
    assert tracker.reference(0.0) is None and tracker.status == "idle"
    assert tracker.offer(plan) and tracker.status == "tracking"
    q_ref, v_ref = tracker.reference(0.05)
    assert q_ref.shape == (robot.n,) and v_ref.shape == (robot.n,)
    for status, bad in zip(("stale", "stale", "fallback"), ("failed", "unsafe", "failed"), strict=True):
        assert not tracker.offer(dataclasses.replace(plan, status=bad))
        assert tracker.status == status
    assert tracker.reference(0.1) is None
    assert tracker.offer(plan) and tracker.status == "tracking"


def test_settings_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"mpc\.knot_dt"):
        PlannerSettings(knot_dt=0.0)
    with pytest.raises(ConfigError, match=r"mpc\.speed_fraction"):
        PlannerSettings(speed_fraction=1.5)
    with pytest.raises(ConfigError, match=r"mpc\.horizon"):
        PlannerSettings.from_dict({"horizon": 3.0})
    assert PlannerSettings.from_dict({"horizon_s": 3.0}).knots == 30


def test_closed_loop_under_the_qp_keeps_every_hard_constraint():
    """A 70 deg turn, replanned every 10 steps (the Python model), tracked by the strict QP (Python core): it turns,
    and what is executed keeps momentum, the limits and every non-adjacent pair."""
    from app.config.scenario import load_scenario
    from app.runner.run import ScenarioRunner

    scenario = load_scenario("sweeps/bases/g1_base_orientation.toml",
                             ['core="python"', "duration_s=1.0", "target.base_rpy_deg=[0.0, 0.0, 70.0]",
                              'planner="mpc"', "mpc.horizon_s=1.5", "mpc.max_iterations=25", "mpc.warm_iterations=4",
                              'mpc.model="python"', "mpc.finish_angle=0.0"])
    runner = ScenarioRunner(scenario)
    s = runner.run().summary
    assert s["final_orientation_error_deg"] < 0.5 * s["initial_orientation_error_deg"]
    assert max(s["max_integrated_angular_momentum"], s["max_integrated_linear_momentum"]) <= 1e-6
    assert s["joint_limit_violations"] == s["velocity_limit_violations"] == s["acceleration_limit_violations"] == 0
    assert s["min_capsule_distance_all_pairs_m"] >= s["safety_margin_m"] - 1e-3
    stats = runner.controller.planner_summary()
    assert stats["planner_solves"] == 10 and stats["planner_steps"] == {"tracking": 100}
