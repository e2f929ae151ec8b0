"""The server loop headless: a real loop process driven through the same command interface the UI uses."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.config.errors import ConfigError
from app.config.scenario import Board
from app.server import commands as cmd
from app.server.loop import LoopProcess, LoopSpec
from app.sim.world import BoardWorld, desired_features_from_rotation

DEG = np.pi / 180.0


@pytest.fixture(scope="module")
def loop():
    with LoopProcess(LoopSpec(robot="g1", speed=5.0)) as lp:
        yield lp


@pytest.fixture
def fresh(loop):
    assert loop.request(cmd.Reset()).ok
    assert loop.request(cmd.SetMode("base_orientation")).ok
    assert loop.request(cmd.SetGains(lambda_=1.0, k_posture=1.0, d_s=0.03)).ok
    loop.request(cmd.ReleaseControl(), sender="a")
    loop.request(cmd.ReleaseControl(), sender="b")
    return loop


def test_starts_paused_at_rest_at_q_d(fresh):
    s0 = fresh.latest()
    time.sleep(0.3)
    s1 = fresh.latest()
    assert s1.run_state == "paused" and s1.t == 0.0 and s1.steps == 0
    np.testing.assert_array_equal(s1.q, s0.q)
    assert np.all(s1.v == 0.0)
    assert s1.orientation_error == 0.0 and s1.qp_status == "paused"


def test_yaw_45_converges_then_pause_freezes_time(fresh):
    assert fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 45 * DEG))).ok
    time.sleep(0.2)
    assert fresh.latest().t == 0.0, "a target alone must not move the robot before Start"
    assert fresh.request(cmd.Start()).ok
    s = fresh.wait_for(lambda s: s.orientation_error < 0.5 * DEG, timeout=60)
    assert s.run_state == "running"
    assert s.min_distance >= s.gains["d_s"] - 1e-3
    assert s.momentum_residual < 1e-9 and s.momentum_norm < 1e-6
    assert s.timing.real_time_factor == pytest.approx(5.0, rel=0.2)
    assert fresh.request(cmd.Pause()).ok
    t_paused = fresh.latest().t
    time.sleep(0.3)
    assert fresh.latest().t == t_paused
    assert fresh.request(cmd.Step(3)).ok
    s = fresh.wait_for(lambda s: s.t >= t_paused + 3 * s.dt - 1e-9, timeout=5)
    time.sleep(0.1)
    assert fresh.latest().steps == s.steps and s.run_state == "paused"


def test_stop_decelerates_to_rest_and_waits(fresh):
    fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 90 * DEG)))
    fresh.request(cmd.Start())
    fresh.wait_for(lambda s: s.t > 1.0 and np.max(np.abs(s.v[6:])) > 0.05, timeout=30)
    assert fresh.request(cmd.Stop()).ok
    s = fresh.wait_for(lambda s: s.run_state == "paused", timeout=30)
    assert np.all(s.v == 0.0)
    assert s.orientation_error < 1e-9, "after a Stop the goal is seeded where the robot came to rest"
    time.sleep(0.3)
    assert fresh.latest().t == s.t
    fresh.request(cmd.Start())
    time.sleep(0.3)
    moved = fresh.latest()
    assert moved.t > s.t
    np.testing.assert_allclose(moved.goal_rpy, s.goal_rpy, err_msg="Start after Stop must not chase the old goal")
    assert moved.orientation_error < 0.2 * DEG


def test_reset_returns_to_q_d(fresh):
    q_d = fresh.latest().q.copy()
    fresh.request(cmd.SetOrientationTarget((0.0, 20 * DEG, 0.0)))
    fresh.request(cmd.Start())
    fresh.wait_for(lambda s: s.t > 1.0, timeout=30)
    assert fresh.request(cmd.Reset()).ok
    s = fresh.latest()
    assert s.run_state == "paused" and s.t == 0.0
    np.testing.assert_allclose(s.q, q_d)
    np.testing.assert_allclose(s.goal_rpy, 0.0, atol=1e-12)


def test_visual_servoing_mode_and_live_gains(fresh, g1):
    assert fresh.request(cmd.SetMode("visual_servoing")).ok
    s = fresh.latest()
    assert s.mode == "visual_servoing" and s.feature_error == 0.0
    assert fresh.request(cmd.SetMode("reorient")).ok
    refused = fresh.request(cmd.SetController("placo"))
    assert not refused.ok and "not reorient" in refused.message
    assert fresh.request(cmd.SetMode("visual_servoing")).ok
    world = BoardWorld(g1, Board.distance_m, Board.size_m, g1.q_d)  # the default session's board
    goal = desired_features_from_rotation(world.oMc0, world.corners, np.array([5 * DEG, -10 * DEG, 0.0]), g1.camera)
    np.testing.assert_allclose(world.features(g1.q_d).s, s.s, atol=1e-12)
    assert fresh.request(cmd.SetFeatureTarget(goal)).ok
    assert fresh.request(cmd.SetGains(lambda_=2.0)).ok
    assert fresh.latest().gains["lambda"] == 2.0
    fresh.request(cmd.Start())
    s = fresh.wait_for(lambda s: s.feature_error < 1e-3, timeout=60)
    assert s.min_distance >= s.gains["d_s"] - 1e-3
    fresh.request(cmd.Pause())
    nan = fresh.request(cmd.SetFeatureTarget(np.full((4, 2), np.nan)))
    assert not nan.ok and "finite" in nan.message
    bad = fresh.request(cmd.SetGains(lambda_=-1.0, k_posture=2.0))
    assert not bad.ok and "lambda" in bad.message
    assert fresh.latest().gains == {"lambda": 2.0, "k_posture": 1.0, "d_s": 0.03}, "a refused set changes nothing"


def test_controller_switch_needs_rest_and_runs_placo(fresh):
    fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 30 * DEG)))
    fresh.request(cmd.Start())
    fresh.wait_for(lambda s: np.max(np.abs(s.v[6:])) > 0.05, timeout=30)
    moving = fresh.request(cmd.SetController("placo"))
    assert not moving.ok and "stop the robot" in moving.message
    fresh.request(cmd.Stop())
    fresh.wait_for(lambda s: s.run_state == "paused", timeout=30)
    assert fresh.request(cmd.SetController("placo")).ok
    fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 45 * DEG)))
    fresh.request(cmd.Start())
    s = fresh.wait_for(lambda s: s.orientation_error < 1.0 * DEG, timeout=60)
    assert s.controller == "placo"
    fresh.request(cmd.Stop())
    fresh.wait_for(lambda s: s.run_state == "paused", timeout=30)
    assert fresh.request(cmd.SetController("hierarchy")).ok


def test_one_operator_and_dropping_it_stops_the_robot(fresh):
    assert fresh.request(cmd.TakeControl(), sender="a").ok
    assert fresh.latest().operator == "a"
    taken = fresh.request(cmd.TakeControl(), sender="b")
    assert not taken.ok and "read-only" in taken.message
    refused = fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 1.0)), sender="b")
    assert not refused.ok and "read-only" in refused.message
    assert fresh.latest().goal_rpy[2] == 0.0
    assert fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 90 * DEG)), sender="a").ok
    assert fresh.request(cmd.Start(), sender="a").ok
    fresh.wait_for(lambda s: np.max(np.abs(s.v[6:])) > 0.05, timeout=30)
    assert fresh.request(cmd.ClientGone(), sender="a").ok
    s = fresh.wait_for(lambda s: s.run_state == "paused", timeout=30)
    assert s.operator == "" and np.all(s.v == 0.0)
    assert fresh.request(cmd.TakeControl(), sender="b").ok
    fresh.request(cmd.ReleaseControl(), sender="b")


def test_releasing_control_stops_the_robot(fresh):
    assert fresh.request(cmd.TakeControl(), sender="a").ok
    fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 90 * DEG)), sender="a")
    fresh.request(cmd.Start(), sender="a")
    fresh.wait_for(lambda s: np.max(np.abs(s.v[6:])) > 0.05, timeout=30)
    assert "stopping" in fresh.request(cmd.ReleaseControl(), sender="a").message
    s = fresh.wait_for(lambda s: s.run_state == "paused", timeout=30)
    assert s.operator == "" and np.all(s.v == 0.0)


def test_gains_are_checked_whichever_controller_runs(fresh):
    assert fresh.request(cmd.SetController("placo")).ok
    for gains, word in ((cmd.SetGains(k_posture=-3.0), "k_posture"), (cmd.SetGains(d_s=5.0), "d_s"),
                        (cmd.SetGains(lambda_=-1.0), "lambda")):
        reply = fresh.request(gains)
        assert not reply.ok and word in reply.message, reply.message
    assert fresh.request(cmd.SetController("hierarchy")).ok
    assert fresh.latest().gains == {"lambda": 1.0, "k_posture": 1.0, "d_s": 0.03}


def test_bad_commands_are_refused_and_the_loop_goes_on(fresh, tmp_path):
    fresh.request(cmd.SetOrientationTarget((0.0, 0.0, 10 * DEG)))
    for bad, word in [
        (cmd.SetOrientationTarget((float("nan"), 0.0, 0.0)), "finite"),
        (cmd.SetOrientationTarget((0.0, float("inf"), 0.0)), "finite"),
        (cmd.SetOrientationTarget(("x", 0.0, 0.0)), "numbers"),
        (cmd.SetFeatureTarget(np.zeros((4, 2))), "switch Mode to visual servoing"),
        (cmd.SetMode("sideways"), "unknown mode"),
        (cmd.SetGains(d_s=1.0), "d_s"),
        (cmd.SetSpeed(0.0), "speed"),
        (cmd.Step(0), "steps"),
        (cmd.LoadScenario(str(tmp_path / "missing.toml")), "missing.toml"),
        ("not a command", "unknown command"),
    ]:
        reply = fresh.request(bad)
        assert not reply.ok and word in reply.message, (bad, reply.message)
    broken = tmp_path / "broken.toml"
    broken.write_text('mode = "base_orientation"\nduration_s = [1\n')
    reply = fresh.request(cmd.LoadScenario(str(broken)))
    assert not reply.ok and "broken.toml" in reply.message
    assert fresh.alive
    s = fresh.latest()
    assert s.goal_rpy[2] == pytest.approx(10 * DEG), "the last valid target is kept"


def test_load_scenario_sets_its_goal_paused(fresh):
    reply = fresh.request(cmd.LoadScenario("scenarios/g1_yaw_90.toml"))
    assert reply.ok, reply.message
    s = fresh.latest()
    assert s.run_state == "paused" and s.scenario == "g1_yaw_90"
    assert s.goal_rpy[2] == pytest.approx(90 * DEG)
    assert s.orientation_error == pytest.approx(90 * DEG)


def test_unknown_robot_fails_to_start_with_its_name():
    with pytest.raises(ConfigError, match="nosuchbot"):
        LoopProcess(LoopSpec(robot="nosuchbot")).start()


def test_bench_loop_prints_one_json_object():
    """The loop benchmark's report format (not its figures: those are the benchmark's job)."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "app.cli", "bench", "--loop", "--json", "--no-browser", "--seconds",
                          "2", "--rates", "1000"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads(out.stdout)
    assert [(r["rate_hz"], r["browser"]) for r in report["loop"]] == [(1000.0, False)]
    assert report["machine"]["cpu"] and report["machine"]["cores"] >= 1
    for r in report["loop"]:
        assert r["steps"] > 0 and r["period_ms_median"] > 0 and r["p99_over_dt"] > 0
        assert r["loop_priority"]
        assert 0 < r["session_step_ms_median"] <= r["session_step_ms_p99"]
        assert r["overrun_fraction"] == pytest.approx(r["overruns"] / r["window_steps"])
        assert isinstance(r["meets_target"], bool)
    bad = subprocess.run([sys.executable, "-m", "app.cli", "bench", "--loop", "--rates", "0"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and "--rates" in bad.stderr


def test_serve_refuses_bad_arguments_by_name():
    import subprocess
    import sys

    for args, word in ((["--robot", "nosuchbot"], "nosuchbot"), (["--port", "70000"], "--port"),
                       (["--speed", "0"], "speed"), (["--scenario", "missing.toml"], "missing.toml"),
                       (["--control-idle", "0.5"], "--control-idle")):
        out = subprocess.run([sys.executable, "-m", "app.cli", "serve", *args], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 2 and word in out.stderr, (args, out.stderr[-500:])


def test_serve_control_idle_is_the_sessions_start_value():
    session = LoopSpec(robot="g1", control_idle_s=5.0).build_session()
    assert session.seat.idle_s == 5.0 and session.snapshot().control_idle_s == 5.0
    session.rig.close()


def test_a_scenario_with_another_dt_sets_the_loop_rate():
    with LoopProcess(LoopSpec(robot="g1", overrides=("dt=0.002",))) as lp:
        assert lp.latest().timing.rate_hz == pytest.approx(500.0)
        assert lp.request(cmd.LoadScenario("scenarios/g1_yaw_90.toml")).ok
        assert lp.request(cmd.Start()).ok
        time.sleep(1.5)
        s = lp.latest()
        assert s.dt == 0.01 and s.timing.rate_hz == pytest.approx(100.0)
        assert s.timing.real_time_factor == pytest.approx(1.0, rel=0.1)


def test_serve_refuses_a_port_in_use():
    import socket
    import subprocess
    import sys

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "app.cli", "serve", "--port", str(port)], capture_output=True,
                             text=True, timeout=120)
    assert out.returncode == 2 and "--port" in out.stderr and str(port) in out.stderr, out.stderr[-500:]


def test_dynamic_simulation_and_rendered_camera_in_the_loop_process(tmp_path):
    """MuJoCo (physics and the EGL renderer) inside the spawned loop process, chosen at run time, and a recorded
    dynamic session that replays identically."""
    from app.record.mcap_file import read_recording
    from app.verify import verify

    path = tmp_path / "dynamic.mcap"
    with LoopProcess(LoopSpec(robot="g1", speed=5.0, record_path=str(path))) as lp:
        assert lp.request(cmd.SetSimulation("dynamic"), timeout=60).ok
        assert lp.request(cmd.SetFeatureSource("rendered"), timeout=60).ok
        assert lp.request(cmd.SetOrientationTarget((0.0, 0.0, 10 * DEG))).ok
        assert lp.request(cmd.Start()).ok
        s = lp.wait_for(lambda s: s.t > 1.0, timeout=60)
        assert s.sim == "dynamic" and s.q_pred is not None and s.prediction_gap < np.radians(0.05)
        # In an orientation mode the camera feeds only the view: it renders when a snapshot asks, not every step.
        assert s.feature_source == "rendered" and s.camera_frame > 0
        s = lp.wait_for(lambda s: s.camera_image is not None, timeout=10)
        assert s.camera_image[:2] == b"\xff\xd8"
        assert lp.request(cmd.Stop()).ok
        lp.wait_for(lambda s: s.run_state == "paused", timeout=60)
    rec = read_recording(path)
    assert rec.complete and rec.steps[-1].sim == "dynamic"
    result = verify(rec)
    assert result.identical, result.describe()
