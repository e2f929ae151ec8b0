"""Image targets with the planner (visual servoing, planner = "mpc"): the attitude an image asks for (the compiled fit
equal to its reference, its Jacobian to finite differences), a target only a turn of the whole body reaches
(planned, then finished by the image task; live too), one no turn reaches (the image task's alone, as with the
strokes), and the scenario key that names such a target."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from app.cli import main as cli_main
from app.config.errors import ConfigError
from app.config.scenario import load_scenario
from app.model.camera import project_points
from app.planner import image_goal
from app.planner.closed_loop import PlanningController
from app.planner.image_goal import ImageGoalSolver
from app.rig import Rig, resolve_target, scenario_goals
from app.server import commands as cmd
from app.server.loop import LoopProcess, LoopSpec

TURN = "scenarios/g1_vs_body_turn_180.toml"
AXIS = "scenarios/g1_vs_optical_axis_90.toml"


def _rig(path: str, *overrides: str) -> Rig:
    return Rig(load_scenario(path, list(overrides)))


def test_the_attitude_an_image_asks_for_is_the_body_turn_that_made_it():
    rig = _rig(TURN)
    s_d = resolve_target(rig.scenario, rig.world, rig.scenario.target, "target")
    solver = rig.controller.image_goals
    aim = solver.solve(rig.q, solver.points(rig.q, rig.features), s_d)
    assert aim.residual < 1e-6
    assert aim.turn == pytest.approx(np.pi, abs=1e-3)
    reference = ImageGoalSolver(rig.robot, solver.planned, compiled=False).solve(
        rig.q, solver.points(rig.q, rig.features), s_d)
    assert np.abs(reference.R - aim.R).max() < 1e-8 and abs(reference.turn - aim.turn) < 1e-8
    # the rigid turn it found puts the camera where the image asks: the features there are s_d
    com = rig.world.com0
    R0 = rig.base_rotation()
    D = aim.R @ R0.T  # the world turn
    oMc = pin.SE3(D @ rig.world.oMc0.rotation, com + D @ (rig.world.oMc0.translation - com))
    assert np.abs(project_points(oMc, rig.world.corners, rig.robot.camera).s - s_d).max() < 1e-6


@pytest.mark.parametrize("near", [False, True], ids=["in_front", "nearer_than_min_depth"])
def test_the_fit_jacobian_matches_finite_differences(near):
    rng = np.random.default_rng(3)
    R = pin.exp3(rng.standard_normal(3))
    com, r, bRc = rng.standard_normal(3), np.array([0.05, 0.0, 0.55]), pin.exp3(rng.standard_normal(3))
    cam = com + R @ r
    ahead = (R @ bRc)[:, 2]
    points = cam + (0.02 if near else 1.0) * ahead + 0.2 * rng.standard_normal((4, 3)) * (0.05 if near else 1.0)
    s_d = 0.1 * rng.standard_normal((4, 2))
    res, J = image_goal.residual(R, com, r, bRc, points, s_d)
    if near:
        assert np.any(res[8:] > 0.0)  # the depth barrier in play
    fd = np.zeros_like(J)
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1e-7
        fd[:, i] = (image_goal.residual(R @ pin.exp3(e), com, r, bRc, points, s_d)[0] -
                    image_goal.residual(R @ pin.exp3(-e), com, r, bRc, points, s_d)[0]) / 2e-7
    assert np.abs(fd - J).max() < 1e-5 * max(1.0, np.abs(J).max())


def _run(tmp_path, path: str, *sets: str) -> dict:
    out = tmp_path / "run"
    assert cli_main(["run", path, *(a for s in sets for a in ("--set", s)), "--out", str(out), "--quiet"]) == 0
    return json.loads((out / "summary.json").read_text())


def test_an_image_only_a_body_turn_reaches_is_planned_and_reached(tmp_path):
    s = _run(tmp_path, TURN)
    assert s["final_feature_error"] <= 1e-3 < 0.5 < s["initial_feature_error"]
    assert s["planner_steps"]["tracking"] > 100 and s["planner_steps"]["finishing"] > 100  # planned, then finished
    assert max(s["max_integrated_angular_momentum"], s["max_integrated_linear_momentum"]) <= 1e-6
    assert s["joint_limit_violations"] == s["velocity_limit_violations"] == s["acceleration_limit_violations"] == 0
    assert s["min_capsule_distance_all_pairs_m"] >= s["safety_margin_m"] - 1e-3
    today = _run(tmp_path, TURN, 'planner="strokes"', "duration_s=8.0")  # the image task alone stops far from it
    assert today["final_feature_error"] > 0.5 and "planner_solves" not in today


def test_an_image_no_turn_reaches_is_the_image_tasks_alone():
    """90 deg about an optical axis that misses the CoM: a turn to its nearest attitude leaves 0.077, more than the
    image task's joints leave; the planner hands it to the image task, step for step today's."""
    runs = []
    for planner in ("mpc", "strokes"):
        rig = _rig(AXIS, f'planner="{planner}"')
        rig.set_goal(scenario_goals(rig.scenario, rig.world)[0][1].value)
        runs.append(np.array([rig.step().v for _ in range(200)]))
        if planner == "mpc":
            c = rig.controller
            assert isinstance(c, PlanningController) and c.finished and not c.solve_times
            assert c.image_goal.residual > c.mpc.image_residual and c.image_goal.turn > np.radians(60.0)
    assert np.array_equal(*runs)


def test_live_an_image_target_is_planned_beside_the_loop():
    rig = _rig(TURN)
    s_d = scenario_goals(rig.scenario, rig.world)[0][1].value
    with LoopProcess(LoopSpec(scenario=TURN)) as loop:
        loop.wait_for(lambda s: s.plan is not None and not s.plan.reason, timeout=120)  # the planner is up
        loop.request(cmd.SetFeatureTarget(s_d))
        loop.request(cmd.Start())
        states = set()
        snap = loop.wait_for(lambda s: states.add(s.plan.state) or s.feature_error < 1e-2, timeout=180)
        assert {"tracking", "finishing"} <= states and snap.plan.solves >= 3
        assert snap.momentum_norm < 1e-6


def test_the_body_turn_key_is_checked_naming_it():
    for text, key in {"target.desired_body_turn_deg=200.0": "target.desired_body_turn_deg",
                      "target.desired_camera_rpy_deg=[0.0, 0.0, 10.0]": "target.desired_body_turn_deg"}.items():
        with pytest.raises(ConfigError) as e:
            load_scenario(TURN, [text])
        assert e.value.key == key


def test_a_new_image_target_mid_turn_that_needs_no_turn_drops_the_turn():
    rig = _rig(TURN)
    c = rig.controller
    rig.set_goal(scenario_goals(rig.scenario, rig.world)[0][1].value)
    for _ in range(30):
        rig.step()
    assert c.stroking and not c.finished  # tracking the turn's plan
    rig.set_goal(rig.features.s.copy())  # what the camera sees now: no turn
    rig.step()
    assert c.finished and not c.stroking and c.image_goal.turn < c.mpc.image_turn_angle
