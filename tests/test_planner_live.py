"""The MPC planner live: in a process of its own beside the loop, chosen from the session, reported when it dies
(the strokes take over), and stopped with the loop."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest

from app.config.errors import Refusal
from app.config.scenario import load_scenario
from app.planner.closed_loop import PlanningController
from app.planner.process import PlannerProcess
from app.server import commands as cmd
from app.server.loop import LoopProcess, LoopSpec
from app.server.session import TeleopSession, default_scenario
from app.ui.status import banner_parts, status_values
from tests.browser_support import wait_until
from tests.faults_support import alive, children

BASE = "sweeps/bases/g1_base_orientation.toml"
MPC = ('planner="mpc"',)


def planner_pid(loop_pid: int) -> int:
    [pid] = [p for p in children(loop_pid) if Path(f"/proc/{p}/comm").read_text().strip() == "orbit-planner"]
    return pid


def ready(loop: LoopProcess):
    """The planner process is up: said while paused, with no command to make the loop publish."""
    return loop.wait_for(lambda s: s.plan is not None and not s.plan.reason, timeout=120)


def test_a_live_session_plans_beside_the_loop_and_replans_a_changed_target():
    with LoopProcess(LoopSpec(overrides=MPC)) as loop:
        first = loop.latest()
        assert first.planner == "mpc" and first.plan.state == "idle"
        snap = ready(loop)
        pid = planner_pid(loop.pid)
        loop.request(cmd.SetOrientationTarget((0.0, 0.0, np.radians(60.0))))
        loop.request(cmd.Start())
        states = set()
        snap = loop.wait_for(lambda s: states.add(s.plan.state) or s.orientation_error < np.radians(1.0),
                             timeout=120)
        assert "tracking" in states and snap.plan.solves >= 3
        assert snap.plan.switches == 1 and snap.plan.switch_ms > 0.0
        assert snap.momentum_norm < 1e-6
        loop.request(cmd.SetOrientationTarget((np.radians(70.0), 0.0, np.radians(60.0))))
        # tracking the new target's plan, and the plan ahead (drawn with `Show plan`) while it is still ahead
        snap = loop.wait_for(lambda s: s.plan.switches == 2 and s.plan.state == "tracking" and
                             len(s.plan.attitudes) == 5, timeout=60)
        assert "tracking" in status_values(snap)["MPC plan"]
    wait_until(lambda: not alive(pid), 30, "the planner process stops with the loop")


def test_a_dead_planner_is_reported_at_once_and_the_strokes_take_the_turn():
    with LoopProcess(LoopSpec(overrides=MPC)) as loop:
        ready(loop)
        loop.request(cmd.SetOrientationTarget((np.radians(90.0), 0.0, 0.0)))
        loop.request(cmd.Start())
        loop.wait_for(lambda s: s.plan.state == "tracking", timeout=60)
        os.kill(planner_pid(loop.pid), signal.SIGKILL)
        snap = loop.wait_for(lambda s: s.plan.gone, timeout=30)
        assert "the planner process was killed by SIGKILL" in snap.plan.gone
        assert any(part.startswith("PLANNER GONE") for part in banner_parts(snap))
        loop.wait_for(lambda s: s.plan.state == "fallback", timeout=30)
        snap = loop.wait_for(lambda s: s.orientation_error < np.radians(1.0), timeout=120)  # the strokes turn it
        assert snap.plan.gone and loop.alive


def test_the_planner_is_chosen_in_a_live_session_and_refused_where_it_does_not_apply():
    session = TeleopSession(default_scenario("g1", []))
    try:
        assert session.snapshot().planner == "strokes" and session.snapshot().plan is None
        assert session.apply(cmd.SetPlanner("mpc")) == "planner mpc"
        assert isinstance(session.controller, PlanningController)
        assert isinstance(session.controller.source, PlannerProcess)
        first = session.controller.source
        with pytest.raises(Refusal) as e:
            session.apply(cmd.SetPlanner("fast"))
        assert e.value.key == "Planner"
        session.apply(cmd.SetController("placo"))
        wait_until(lambda: not alive(first.pid), 30, "the planner's process stops with its controller")
        with pytest.raises(Refusal) as e:
            session.apply(cmd.SetPlanner("none"))
            session.apply(cmd.SetPlanner("mpc"))
        assert "PlaCo" in str(e.value)
        session.apply(cmd.SetController("hierarchy"))
        session.apply(cmd.SetOrientationTarget((0.0, 0.0, 0.5)))
        session.apply(cmd.Start())
        for _ in range(20):
            session.advance()
        with pytest.raises(Refusal) as e:
            session.apply(cmd.SetPlanner("strokes"))
        assert "stop the robot" in str(e.value)
        session.load(load_scenario(BASE, list(MPC)))  # a scenario with the planner loads live too
        assert session.snapshot().planner == "mpc"
    finally:
        session.close()


def test_a_live_session_with_the_planner_re_runs_bit_for_bit_from_its_recording(tmp_path):
    """The plans come from another process, on its own time: the file keeps each answer with its step, and the
    replay gives them back. A recording begun after plans moved the robot is refused, naming why."""
    from app.record.mcap_file import read_recording
    from app.verify import verify

    path = tmp_path / "live.mcap"
    spec = LoopSpec(overrides=MPC, record_dir=str(tmp_path), record_path=str(path))
    with LoopProcess(spec) as loop:
        ready(loop)
        loop.request(cmd.SetOrientationTarget((0.0, np.radians(50.0), np.radians(40.0))))
        loop.request(cmd.Start())
        loop.wait_for(lambda s: s.plan.solves >= 5, timeout=60)
        loop.request(cmd.SetOrientationTarget((np.radians(-40.0), 0.0, np.radians(40.0))))  # mid-turn
        loop.wait_for(lambda s: s.plan.switches == 2 and s.orientation_error < np.radians(1.0), timeout=120)
        loop.request(cmd.Pause())
        later = loop.request(cmd.StartRecording("later"))  # the robot has moved on plans: not replayable
        steps = loop.latest().steps
        loop.request(cmd.Step(5))
        loop.wait_for(lambda s: s.steps == steps + 5, timeout=30)
        loop.request(cmd.StopRecording())
    rec = read_recording(path)
    assert len(rec.plans) >= 5 and any(e["plan"] for e in rec.plans)
    result = verify(rec)
    assert result.identical and result.steps_replayed == len(rec.steps), result.describe()
    from app.ui.replay import ReplayApp
    from app.ui.world_view import free_port

    replay = ReplayApp(rec, port=free_port())  # a replay draws the plans as the live page did
    try:
        shown = next(e for e in rec.plans if e["preview"])
        replay._show(replay.index_at(shown["t"]))
        assert replay.plan_layer.shown == len(shown["preview"]) == 5
    finally:
        replay.close()
    later_rec = read_recording(later.message.removeprefix("recording to "))
    with pytest.raises(ValueError, match="began after the MPC planner had moved the robot"):
        verify(later_rec)
