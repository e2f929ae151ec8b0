"""The session the loop steps, driven directly (no process, no clock): rate-limited targets, Stop within the
limits, stall reporting, scenario timelines, who drives; and the UI's pure helpers (marker edits and the views the
robot can take, number entry, status and plot data, the panel's fault)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.config.errors import ConfigError, Refusal
from app.config.scenario import Board, Occlusion
from app.server import commands as cmd
from app.server.session import TeleopSession, default_scenario
from app.ui.camera_view import clamp_to_image, pattern_edit
from app.ui.panel import _text

DEG = np.pi / 180.0


@pytest.fixture(scope="module")
def session(g1):
    return TeleopSession(default_scenario("g1"), robot=g1)


def run(session, steps):
    vs = []
    for _ in range(steps):
        session.advance()
        vs.append(session.v.copy())
    return np.array(vs)


def test_a_goal_jump_becomes_a_ramp_within_the_limits(session):
    session.apply(cmd.Reset())
    session.apply(cmd.SetOrientationTarget((0.0, 0.0, 90 * DEG)))
    session.apply(cmd.Start())
    dt, rate = session.settings.dt, session.limits.max_orientation_rate
    R_prev = session.rig.R_cmd.copy()
    steps = []
    vs = []
    for _ in range(400):
        session.advance()
        steps.append(np.linalg.norm(pin.log3(R_prev.T @ session.rig.R_cmd)))
        R_prev = session.rig.R_cmd.copy()
        vs.append(session.v.copy())
    assert max(steps) <= rate * dt + 1e-12
    assert steps[0] == pytest.approx(rate * dt), "the ramp starts at once"
    lim = session.robot.limits
    v = np.array(vs)[:, 6:]
    acc = np.abs(np.diff(v, axis=0)) / dt
    assert np.all(np.abs(v) <= lim.v_max + 1e-9)
    assert np.all(acc <= lim.a_max + 1e-6)


def test_stop_brakes_within_a_max_then_waits(session):
    session.apply(cmd.Reset())
    session.apply(cmd.SetOrientationTarget((0.0, 0.0, 90 * DEG)))
    session.apply(cmd.Start())
    run(session, 150)
    assert np.max(np.abs(session.v[6:])) > 0.05
    assert session.apply(cmd.Stop()) == "stopping"
    v0 = session.v.copy()
    vs = run(session, 300)
    assert session.run_state == "paused" and session.at_rest()
    braked = session.snapshot().stopped
    assert braked.startswith("stopped: at rest after ") and float(braked.split()[4]) > 0.0, braked
    v = np.vstack([v0, vs])[:, 6:]
    acc = np.abs(np.diff(v, axis=0)) / session.settings.dt
    assert np.all(acc <= session.robot.limits.a_max + 1e-6)
    assert session.orientation_error() < 1e-9, "the goal is seeded where the robot stopped"
    t = session.t
    run(session, 10)
    assert session.t == t, "paused after a Stop: time does not advance"


def test_an_unreachable_pitch_says_stalled_at_joint_limits(session):
    """Without gaits (a robot that has none), the one-shot task stops at joint limits and says so."""
    session.apply(cmd.Reset())
    gaits, session.controller.gaits = session.controller.gaits, []
    try:
        session.apply(cmd.SetOrientationTarget((0.0, 170 * DEG, 0.0)))
        session.apply(cmd.Start())
        run(session, 1200)
        assert session.orientation_error() > 10 * DEG
        assert session.stalled.startswith("stalled at joint limits: "), session.stalled
        assert session.snapshot().stalled == session.stalled
        session.apply(cmd.SetOrientationTarget((0.0, 0.0, 0.0)))
        assert session.stalled == "", "a new goal clears the stall"
    finally:
        session.controller.gaits = gaits


def test_a_scenario_timeline_changes_the_goal_on_time(session, tmp_path):
    path = tmp_path / "steps.toml"
    path.write_text('robot = "g1"\nmode = "base_orientation"\nduration_s = 3.0\n[target]\nbase_rpy_deg = [0, 0, 10]\n'
                    '[[changes]]\nat_s = 0.5\nbase_rpy_deg = [0, 0, -10]\n')
    session.apply(cmd.LoadScenario(str(path)))
    assert np.degrees(session.snapshot().goal_rpy[2]) == pytest.approx(10.0)
    session.apply(cmd.Start())
    run(session, 49)
    assert np.degrees(pin.rpy.matrixToRpy(session.rig.R_goal)[2]) == pytest.approx(10.0)
    run(session, 2)
    assert np.degrees(pin.rpy.matrixToRpy(session.rig.R_goal)[2]) == pytest.approx(-10.0)
    session.apply(cmd.LoadScenario("scenarios/g1_yaw_90.toml"))


def test_commands_name_what_is_wrong(session, tmp_path):
    session.apply(cmd.Start())
    with pytest.raises(Refusal, match="Step"):
        session.apply(cmd.Step(1))
    session.apply(cmd.Pause())
    with pytest.raises(Refusal, match="desired features"):
        session.apply(cmd.SetFeatureTarget(np.full((4, 2), 3.0)))  # far outside the image
    with pytest.raises(Refusal, match="desired features"):
        session.apply(cmd.SetFeatureTarget(np.zeros((3, 2))))
    talos = tmp_path / "talos.toml"
    talos.write_text('robot = "talos"\nmode = "base_orientation"\nduration_s = 1.0\n'
                     '[target]\nbase_rpy_deg = [0, 0, 1]\n')
    with pytest.raises(ConfigError, match="talos"):  # a file's: bad input at a file boundary, not a refusal
        session.apply(cmd.LoadScenario(str(talos)))
    assert session.robot.config.name == "g1"
    with pytest.raises(Refusal) as refused:
        session.apply(cmd.Start(), sender="viewer")
    assert not isinstance(refused.value, ConfigError) and str(refused.value).startswith("Start: read-only")


def test_marker_edits_keep_the_pattern_in_the_image(g1):
    cam = g1.camera
    start = np.array([[100.0, 80.0], [200.0, 80.0], [200.0, 160.0], [100.0, 160.0]])
    one = pattern_edit(start, 2, start[2], start[2] + (5.0, -3.0), "shift")
    np.testing.assert_allclose(one - start, [[0, 0], [0, 0], [5, -3], [0, 0]])
    moved = pattern_edit(start, 0, start[0], start[0] + (7.0, 2.0), None)  # no geometry at hand: a translation
    np.testing.assert_allclose(moved - start, np.tile([7.0, 2.0], (4, 1)))
    c = start.mean(axis=0)
    turned = pattern_edit(start, 1, start[1], c + np.array([[0, -1], [1, 0]]) @ (start[1] - c), "cmd/ctrl")
    np.testing.assert_allclose(np.linalg.norm(turned - c, axis=1), np.linalg.norm(start - c, axis=1))
    np.testing.assert_allclose(turned.mean(axis=0), c)
    scaled = pattern_edit(start, 1, start[1], c + 1.5 * (start[1] - c), "alt")
    np.testing.assert_allclose(scaled - c, 1.5 * (start - c))
    out = clamp_to_image(start + np.array([500.0, -500.0]), cam, 10.0)
    assert np.all(cam.in_image(cam.from_pixels(out), 9.999))
    np.testing.assert_allclose(cam.to_pixels(cam.from_pixels(start)), start)


def test_number_entry_helpers():
    assert _text(-0.00001, 4) == "0" and _text(30.0, 4) == "30" and _text(0.125, 2) == "0.12"


def test_dynamic_simulation_and_rendered_camera_switched_in_a_session(g1):
    """The Simulation and Features choices of the UI: physics steps the robot, the prediction runs beside it,
    the rendered frame reaches the snapshot, an occluded marker holds the robot and says which."""
    session = TeleopSession(default_scenario("g1"), robot=g1)
    with pytest.raises(Refusal, match="Simulation"):
        session.apply(cmd.SetSimulation("quantum"))
    session.apply(cmd.SetOrientationTarget((0.0, 0.0, -10 * DEG)))  # first a kinematic motion, then a switch
    session.apply(cmd.Start())
    run(session, 100)
    session.apply(cmd.Stop())
    while session.run_state != "paused":
        session.advance()
    assert session.apply(cmd.SetSimulation("dynamic")) == "simulation dynamic"
    session.apply(cmd.SetOrientationTarget((0.0, 0.0, 20 * DEG)))
    session.apply(cmd.Start())
    run(session, 150)
    snap = session.snapshot()
    assert snap.sim == "dynamic" and snap.q_pred is not None
    assert 0.0 < snap.prediction_gap < np.radians(0.05)
    assert session.message == "" or "failed" not in session.message
    assert snap.orientation_error < np.radians(30.0) - 0.1  # it turned, by physics
    with pytest.raises(Refusal, match="stop the robot"):
        session.apply(cmd.SetSimulation("kinematic"))
    record = session.step_record()
    assert record.sim == "dynamic" and record.q_pred is not None

    session.apply(cmd.Reset())
    assert session.apply(cmd.SetFeatureSource("rendered")) == "features rendered"
    session.apply(cmd.SetMode("visual_servoing"))
    snap = session.snapshot()
    assert snap.feature_source == "rendered" and snap.camera_image[:2] == b"\xff\xd8"  # a JPEG frame
    assert snap.camera_message == ""
    np.testing.assert_allclose(session.rig.features.s, session.rig.world.features(session.q).s, atol=0.3 / g1.camera.fy)
    session.rig.camera.occlusions = (Occlusion(marker=1, from_s=0.0, to_s=100.0),)  # green, from now on
    session.rig.camera.reset()
    session.apply(cmd.SetFeatureTarget(session.rig.s_goal + np.array([0.02, 0.0])))
    session.apply(cmd.Start())
    run(session, 30)
    snap = session.snapshot()
    assert "green" in snap.camera_message and "holding" in snap.qp_status
    assert np.max(np.abs(snap.v[6:])) < session.limits.rest_speed  # measured: the servos hold it still


def test_a_target_beyond_one_reconfiguration_is_reached_with_strokes_not_stalled(g1):
    """A 170 deg pitch from the browser: the one-shot task stalls, the controller turns to strokes by itself, the
    status shows the plan instead of "stalled", and the robot gets there."""
    session = TeleopSession(default_scenario("g1"), robot=g1)
    session.apply(cmd.SetOrientationTarget((0.0, 170 * DEG, 0.0)))
    session.apply(cmd.Start())
    shown = set()
    for _ in range(2000):
        session.advance()
        snap = session.snapshot(detail=False)
        assert not snap.stalled, snap.stalled
        if snap.strokes:
            shown.add(snap.strokes.split(":")[0])
        if snap.orientation_error < DEG:
            break
    assert snap.orientation_error < DEG, np.degrees(snap.orientation_error)
    assert any("pitch" in s for s in shown), shown


def test_a_reorient_scenario_loads_and_runs_in_a_session(g1, tmp_path):
    from tests.conftest import SCENARIOS

    session = TeleopSession(default_scenario("g1"), robot=g1)
    session.apply(cmd.LoadScenario(str(SCENARIOS / "g1_reorient_combined.toml")))
    assert session.mode == "reorient"
    session.apply(cmd.Start())
    run(session, 300)
    snap = session.snapshot(detail=False)
    assert snap.strokes.startswith(("approach", "stroke")), snap.strokes
    assert snap.orientation_error < np.radians(170.0)


def test_a_full_yaw_turn_typed_in_the_browser_is_a_full_turn(g1):
    """360 deg yaw is the start orientation as a matrix: the session turns it into waypoints, and the robot turns
    a whole revolution with strokes."""
    session = TeleopSession(default_scenario("g1"), robot=g1)
    assert "waypoints" in session.apply(cmd.SetOrientationTarget((0.0, 0.0, 360 * DEG)))
    session.apply(cmd.Start())
    yaw_turned = 0.0
    R_prev = session.base_rotation()
    for _ in range(1500):
        session.advance()
        R = session.base_rotation()
        yaw_turned += pin.log3(R_prev.T @ R)[2]
        R_prev = R
    assert yaw_turned > np.radians(330.0), np.degrees(yaw_turned)
    assert session.orientation_error() < np.radians(1.0)


def test_gains_changed_while_running_reach_the_controller(g1):
    """Live gains act on the running controller: a larger d_s pushes the pair held at the old one apart, and a
    larger lambda speeds up the servoing from the step it is set (against the same run left alone)."""
    from app.sim.world import BoardWorld, desired_features_from_rotation

    s = TeleopSession(default_scenario("g1"), robot=g1)
    s.apply(cmd.SetOrientationTarget((0.0, 0.0, 90 * DEG)))
    s.apply(cmd.Start())
    run(s, 600)
    assert s.step_record().min_distance < 0.031, "a pair is held at d_s = 30 mm during the turn"
    s.apply(cmd.SetGains(d_s=0.05))  # raises if refused
    run(s, 400)
    assert s.settings.d_s == 0.05 and s.step_record().min_distance > 0.049

    world = BoardWorld(g1, Board.distance_m, Board.size_m, g1.q_d)  # the default session's board
    goal = desired_features_from_rotation(world.oMc0, world.corners, np.array([5 * DEG, -10 * DEG, 0.0]), g1.camera)
    errors = []
    for lam in (None, 4.0):
        s = TeleopSession(default_scenario("g1"), robot=g1)
        s.apply(cmd.SetMode("visual_servoing"))
        s.apply(cmd.SetFeatureTarget(goal))
        s.apply(cmd.Start())
        run(s, 100)
        if lam is not None:
            s.apply(cmd.SetGains(lambda_=lam))
        run(s, 200)
        errors.append(s.feature_error())
    assert errors[1] < 0.5 * errors[0], errors


def test_paused_at_q_d_the_status_has_the_minimum_distance(g1):
    """Before the first step there is no QP solution, but the distance at q_d is known (97.5 mm on G1), not '-'."""
    s = TeleopSession(default_scenario("g1"), robot=g1)
    d = s.snapshot().min_distance
    report = g1.config.directory / "capsules.toml"
    from app.config.fields import read_toml

    assert d == pytest.approx(read_toml(report)["report"]["min_distance_at_q_d_m"], abs=2e-5)


def test_the_record_the_loop_queues_is_the_session_state(session):
    """`packed_step_record` (what the loop queues each step) unpacks to the state it was taken from, the damper
    pairs the compiled core reads cheaply included (the same names `_last` gives), in both simulations."""
    from app.control.controller import HierarchicalController
    from app.record.records import StepRecord

    session.apply(cmd.SetOrientationTarget((60 * DEG, 0.0, 0.0)))
    session.apply(cmd.Start())
    seen_pairs = 0
    for k in range(300):
        session.advance()
        if k == 150:
            session.apply(cmd.Stop())
        rec = StepRecord.unpack(session.packed_step_record())
        assert rec.step == session.steps and rec.t == session.t and rec.run_state == session.run_state
        np.testing.assert_array_equal(rec.q, session.q)
        np.testing.assert_array_equal(rec.v, session.v)
        np.testing.assert_array_equal(rec.goal_rpy, pin.rpy.matrixToRpy(session.rig.R_goal))
        np.testing.assert_array_equal(rec.s_cmd, session.rig.s_cmd)
        assert rec.momentum_norm == float(np.linalg.norm(session.rig.h))
        assert rec.min_distance == session.rig.last.min_distance and rec.qp_status == session.rig.last.status
        assert rec.active_pairs == HierarchicalController.active_pairs(session.controller)
        seen_pairs += bool(rec.active_pairs)
        assert rec.q_pred is None
    assert seen_pairs > 0  # the roll turn brings capsules within the dampers' reach
    session.apply(cmd.Reset())
    session.apply(cmd.SetSimulation("dynamic"))
    session.apply(cmd.SetOrientationTarget((0.0, 0.0, 20 * DEG)))
    session.apply(cmd.Start())
    run(session, 20)
    rec = session.step_record()
    assert rec.sim == "dynamic" and rec.prediction_gap == session.rig.sim.prediction_gap()
    np.testing.assert_array_equal(rec.q_pred, session.rig.sim.q_pred)


def test_who_drives_a_watcher_asks_and_control_passes(g1):
    """Request, keep, give; a release or the operator leaving hands control to the browser that asked; every
    hand-over brings the robot to rest; the local process grants it (the app, for an idle operator)."""
    s = TeleopSession(default_scenario("g1"), robot=g1)
    assert s.apply(cmd.RequestControl(), sender="a") == "in control", "nobody held it"
    assert s.apply(cmd.RequestControl(), sender="b") == "asked the operator"
    assert s.snapshot().control_request == "b" and s.operator == "a"
    with pytest.raises(Refusal, match="already asked"):
        s.apply(cmd.RequestControl(), sender="c")
    with pytest.raises(Refusal, match="only the operator"):
        s.apply(cmd.GrantControl(), sender="b")
    with pytest.raises(Refusal, match="read-only"):
        s.apply(cmd.Start(), sender="b")
    assert s.apply(cmd.DenyControl(), sender="a").startswith("kept control")
    assert s.seat.request == "" and s.operator == "a"
    s.apply(cmd.SetOrientationTarget((0.0, 0.0, 60 * DEG)), sender="a")
    s.apply(cmd.Start(), sender="a")
    run(s, 100)
    s.apply(cmd.RequestControl(), sender="b")
    message = s.apply(cmd.GrantControl(reason="the operator was idle for 60 s"))  # the app, as the local process
    assert message == "control passed to b (the operator was idle for 60 s): stopping" and s.operator == "b"
    while s.run_state == "stopping":
        s.advance()
    assert s.snapshot().stopped and s.at_rest()
    s.apply(cmd.RequestControl(), sender="a")
    assert s.apply(cmd.ClientGone(), sender="b").startswith("control passed to a (the operator left)")
    s.apply(cmd.RequestControl(), sender="c")
    assert s.apply(cmd.ClientGone(), sender="c") == "watcher left" and s.seat.request == ""
    s.apply(cmd.RequestControl(), sender="c")
    assert s.apply(cmd.ReleaseControl(), sender="a").startswith("control passed to c (released by the operator)")
    with pytest.raises(Refusal, match="Control idle"):
        s.apply(cmd.SetControlIdle(1.0), sender="c")
    assert s.apply(cmd.SetControlIdle(30.0), sender="c") == "control passes after 30 s idle"
    assert s.snapshot().control_idle_s == 30.0


def test_a_stop_shows_as_stopped_until_the_robot_moves_again(g1):
    """The loop's contract stays (a Stop ends paused); what the operator sees is `stopped`, and how long the braking
    took, until Start, Pause, Step or Reset."""
    from app.ui.status import run_state

    s = TeleopSession(default_scenario("g1"), robot=g1)
    assert s.apply(cmd.Stop()) == "stopped" and run_state(s.snapshot()) == "stopped"
    s.apply(cmd.Step(2))
    assert run_state(s.snapshot()) == "paused"
    s.apply(cmd.SetOrientationTarget((0.0, 0.0, 40 * DEG)))
    s.apply(cmd.Start())
    run(s, 80)
    assert s.apply(cmd.Stop()) == "stopping" and run_state(s.snapshot()) == "stopping"
    assert s.apply(cmd.Stop()) == "stopping", "a second Stop while braking changes nothing"
    t_stop = s.t
    while s.run_state == "stopping":
        s.advance()
    snap = s.snapshot()
    assert run_state(snap) == "stopped" and snap.run_state == "paused"
    assert snap.stopped == f"stopped: at rest after {s.t - t_stop:.2f} s of braking"
    np.testing.assert_allclose(snap.goal_rpy, pin.rpy.matrixToRpy(s.base_rotation()), atol=1e-12)
    s.apply(cmd.Start())
    assert s.snapshot().stopped == ""
