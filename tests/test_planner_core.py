"""The compiled planner (app.planner._planner_core) against its readable reference (model.py): one knot's calc and
calcDiff at random states, a whole solve, the distances; and its own derivatives against finite differences."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from app.config.controller import PlannerSettings
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.model.robot_model import RobotModel
from app.planner.planner import Planner

SHORT = PlannerSettings(knot_dt=0.1, horizon_s=1.0, max_iterations=15, warm_iterations=4)


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def planners(robot):
    capsules = CapsuleSet(robot.model, robot.config.capsules, non_adjacent_pairs(robot))
    return (Planner(robot, capsules, dataclasses.replace(SHORT, model="python")),
            Planner(robot, capsules, SHORT))


def _states(robot, planner, rng, count):
    """Random states around q_d, some with joints past their ranges and pairs in contact (every penalty active
    somewhere), each with a random control and held joints."""
    P, m = planner.planned, len(planner.planned)
    for _ in range(count):
        q_joints = robot.q_d[7:] + 0.1 * rng.standard_normal(robot.n)
        theta = robot.q_d[7 + P] + 0.4 * rng.standard_normal(m)
        x = np.concatenate([0.8 * rng.standard_normal(3), theta, 2.5 * rng.standard_normal(m)])
        yield q_joints, x, 6.0 * rng.standard_normal(m)


@pytest.mark.parametrize("posture", [False, True], ids=["attitude", "attitude_and_posture"])
def test_compiled_knots_equal_the_python_model(robot, planners, posture):
    py, cc = planners
    goal = pin.exp3(np.array([0.4, 1.2, -0.5]))
    py._set_goal(np.eye(3), goal, posture=posture)
    cc._set_goal(np.eye(3), goal, posture=posture)
    rng = np.random.default_rng(11)
    active = np.zeros(4, dtype=bool)  # limits, speed, pairs, accelerations seen active
    for q_joints, x, u in _states(robot, py, rng, 25):
        py.kin.set_held(q_joints)
        cc.core.set_held(q_joints)
        r, _ = py.running[0].residuals(x, u)
        m = py.running[0].m
        active |= [np.any(r[3 + 3 * m:3 + 4 * m]), np.any(r[3 + 4 * m:3 + 5 * m]), np.any(r[3 + 5 * m:]), True]
        for terminal in (False, True):
            mdl = py.terminal if terminal else py.running[0]
            data = mdl.createData()
            if terminal:
                mdl.calc(data, x)
                mdl.calcDiff(data, x)
            else:
                mdl.calc(data, x, u)
                mdl.calcDiff(data, x, u)
            got = cc.core.knot(x, None if terminal else u, terminal)
            names = ["xnext", "Lx", "Lxx"] + ([] if terminal else ["Fx", "Fu", "Lu", "Luu", "Lxu"])
            for name in names:
                ref = np.asarray(getattr(data, name))
                assert np.abs(got[name] - ref).max() <= 1e-10 * max(1.0, np.abs(ref).max()), name
            assert got["cost"] == pytest.approx(data.cost, rel=1e-12, abs=1e-12)
        theta = x[3:3 + m]
        assert np.abs(cc.core.distances(theta) - py.kin.distances(theta)).max() < 1e-12
    assert active.all()


def test_compiled_solve_equals_the_python_solve(robot, planners):
    py, cc = planners
    goal = pin.exp3(np.radians(70.0) * np.array([0.0, 0.6, 0.8]))
    plans = []
    for planner in (py, cc):
        planner.reset()
        first = planner.plan(robot.q_d, np.zeros(robot.nv), goal)
        plans.append((first, planner.plan(robot.q_d, np.zeros(robot.nv), goal, t=0.1, warm=first)))
    for a, b in zip(*plans, strict=True):
        assert a.iterations == b.iterations and a.status == b.status
        assert np.abs(a.xs - b.xs).max() < 1e-8 and np.abs(a.us - b.us).max() < 1e-6
        assert abs(a.min_distance - b.min_distance) < 1e-9


def test_a_guarded_solve_keeps_the_pairs_the_unguarded_one_cuts_through(robot, planners):
    """A new goal mid-turn: five FDDP iterations bring a pair under the plan bound; guarded (as live), the same five
    keep it, in both models alike."""
    A, B = pin.rpy.rpyToMatrix(*np.radians([0.0, 40.0, 40.0])), pin.rpy.rpyToMatrix(*np.radians([-100.0, -90.0, -70.0]))
    plans = {}
    for planner in planners:
        P = planner.planned
        planner.reset()
        first = planner.plan(robot.q_d, np.zeros(robot.nv), A)
        phi, theta, w, _ = first.state_at(0.3)
        q, v = robot.q_d.copy(), np.zeros(robot.nv)
        q[7 + P], v[6 + P] = theta, w
        q[3:7] = pin.Quaternion(first.R_ref @ pin.exp3(phi)).coeffs()
        for guard in (False, True):
            planner.reset()
            planner.plan(robot.q_d, np.zeros(robot.nv), A)  # the first goal's chart again
            plans[planner.settings.model, guard] = planner.plan(q, v, B, t=0.3, warm=first, iterations=5, reg=1e-3,
                                                                guard=guard)
    for model in ("python", "compiled"):
        cut, kept = plans[model, False], plans[model, True]
        assert cut.status == "unsafe" and cut.min_distance < planners[0].d_unsafe, (model, cut.min_distance)
        assert kept.status == "iteration_limit" and kept.min_distance >= planners[0].d_unsafe, model
        assert kept.iterations == 5 and kept.cost < cut.cost
    a, b = plans["python", True], plans["compiled", True]
    assert np.abs(a.xs - b.xs).max() < 1e-8 and np.abs(a.us - b.us).max() < 1e-6


def test_a_guarded_solve_from_a_warm_start_that_cuts_through_starts_braking(robot, planners):
    """A previous plan whose rollout from here drives the joints through the body (every joint at its acceleration
    bound, no feedback): unguarded, the solve starts from it and stays in collision; guarded, from the braking
    guess, and keeps the bound."""
    goal = pin.rpy.rpyToMatrix(*np.radians([0.0, 40.0, 40.0]))
    for planner in planners:
        planner.reset()
        first = planner.plan(robot.q_d, np.zeros(robot.nv), goal)
        flat_out = dataclasses.replace(first, us=np.repeat(planner.bounds.a_limit[None], len(first.us), axis=0),
                                       K=np.zeros_like(first.K))
        cut, kept = (planner.plan(robot.q_d, np.zeros(robot.nv), goal, warm=flat_out, iterations=1, guard=guard)
                     for guard in (False, True))
        assert cut.status == "unsafe" and cut.min_distance < 0.0, planner.settings.model
        assert kept.status == "iteration_limit" and kept.min_distance >= planner.d_unsafe, planner.settings.model


def _fd(f, x, eps=1e-6):
    return np.array([(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(len(x))]).T


@pytest.mark.parametrize("posture", [False, True], ids=["attitude", "attitude_and_posture"])
def test_compiled_derivatives_match_finite_differences(robot, planners, posture):
    _, cc = planners
    core = cc.core
    cc._set_goal(np.eye(3), pin.exp3(np.array([-0.3, 0.9, 1.1])), posture=posture)
    rng = np.random.default_rng(5)
    for q_joints, x, u in _states(robot, cc, rng, 4):
        core.set_held(q_joints)
        got = core.knot(x, u, False)
        assert np.abs(_fd(lambda y, u=u: core.knot(y, u, False)["xnext"], x) - got["Fx"]).max() < 1e-6
        assert np.abs(_fd(lambda y, x=x: core.knot(x, y, False)["xnext"], u) - got["Fu"]).max() < 1e-6
        # Lx and Lu are the cost's exact gradient (the Hessians alone are Gauss-Newton); the cost is large (pairs in
        # contact), so its differences are taken over a wider step and compared at its scale
        lx = _fd(lambda y, u=u: np.array([core.knot(y, u, False)["cost"]]), x, eps=1e-5)[0]
        lu = _fd(lambda y, x=x: np.array([core.knot(x, y, False)["cost"]]), u, eps=1e-3)[0]
        scale = 1e-12 * max(1.0, got["cost"])
        assert np.abs(lx - got["Lx"]).max() < scale / 1e-5 and np.abs(lu - got["Lu"]).max() < scale / 1e-3
        end = core.knot(x, None, True)  # the terminal knot: its own weights (the goal's posture among them)
        lt = _fd(lambda y: np.array([core.knot(y, None, True)["cost"]]), x, eps=1e-5)[0]
        assert np.abs(lt - end["Lx"]).max() < 1e-12 * max(1.0, end["cost"]) / 1e-5
