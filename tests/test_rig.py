"""The rig is the one step: a session and a headless run of one scenario step alike, on the scenario's core."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.config.scenario import load_scenario, parse_scenario
from app.runner.run import ScenarioRunner
from app.server import commands as cmd
from app.server.session import TeleopSession, default_scenario
from app.sim.kinematic import CompiledKinematicSimulation, KinematicSimulation
from tests.conftest import SCENARIOS


def test_a_session_steps_the_simulation_of_its_core(g1):
    """The session built its simulation without the scenario's core: `core = "python"` stepped the compiled one."""
    python = TeleopSession(default_scenario("g1", ['core="python"']), robot=g1)
    assert type(python.rig.sim) is KinematicSimulation
    compiled = TeleopSession(default_scenario("g1"), robot=g1)
    assert type(compiled.rig.sim) is CompiledKinematicSimulation
    python.apply(cmd.SetSimulation("dynamic"))
    assert type(python.rig.sim.prediction) is KinematicSimulation, "the dynamic simulation's prediction too"


def _session_records(scenario, robot, steps: int) -> list:
    session = TeleopSession(scenario, robot=robot, use_scenario_target=True)
    session.apply(cmd.Start())
    out = []
    for _ in range(steps):
        assert session.advance()
        out.append(session.step_record())
    return out


def _same(a, b) -> list[str]:
    """The fields of two step records that differ (`step_ms` is a timing)."""
    out = []
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "step_ms":
            continue
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            same = (x is None) == (y is None) and (x is None or np.array_equal(x, y))
        else:
            same = x == y or (isinstance(x, float) and np.isnan(x) and np.isnan(y))
        if not same:
            out.append(f.name)
    return out


@pytest.mark.parametrize("name, overrides", [
    ("g1_yaw_90", ["duration_s=0.8"]),
    ("g1_vs_pan25_tilt10", ["duration_s=0.8"]),
    ("g1_reorient_yaw_360", ["duration_s=0.8", 'core="python"']),
])
def test_a_session_of_a_scenario_is_its_headless_run_step_for_step(g1, name, overrides):
    scenario = load_scenario(SCENARIOS / f"{name}.toml", overrides)
    recorded = []
    ScenarioRunner(scenario, robot=g1).run(observer=recorded.append)
    stepped = _session_records(scenario, g1, scenario.steps)
    assert len(recorded) == len(stepped) == scenario.steps
    for k, (a, b) in enumerate(zip(recorded, stepped, strict=True)):
        assert not _same(a, b), f"step {k + 1}: {_same(a, b)} differ"


def test_a_scenarios_goal_changes_reach_a_session_at_the_runs_steps(g1):
    data = {"name": "changes", "robot": "g1", "mode": "base_orientation", "duration_s": 0.6,
            "target": {"base_rpy_deg": [0, 0, 20]},
            "changes": [{"at_s": 0.21, "base_rpy_deg": [0, 10, 20]},
                        {"at_s": 0.4, "base_rpy_deg": [-5, 10, 0]}]}
    scenario = parse_scenario(data, source="test")
    recorded = []
    ScenarioRunner(scenario, robot=g1).run(observer=recorded.append)
    stepped = _session_records(scenario, g1, scenario.steps)
    goals = [tuple(np.round(np.degrees(r.goal_rpy), 6)) for r in recorded]
    assert len(set(goals)) == 3, "the run met all three goals"
    for k, (a, b) in enumerate(zip(recorded, stepped, strict=True)):
        assert not _same(a, b), f"step {k + 1}: {_same(a, b)} differ"


@pytest.mark.parametrize("name", ["session_g1_yaw.mcap", "scenario_g1_yaw_90_1s.mcap"])
def test_recordings_made_before_the_rig_verify(name):
    """Identical, or the largest difference with the news that the code changed since the recording."""
    from app.record.mcap_file import read_recording
    from app.verify import verify

    rec = read_recording(SCENARIOS.parent / "tests" / "data" / "before_rig" / name)
    result = verify(rec)
    assert result.steps_replayed == result.steps_recorded == len(rec.steps) >= 100
    assert result.identical or ("code changed since the recording" in result.note
                                and np.isfinite(result.max_q_difference)), result.describe()


@pytest.mark.parametrize("key", ["g1_reorient_pitch_180", "g1_vs_pan25_tilt10", "g1_roll_90", "g1_yaw_90@python"])
def test_shipped_scenarios_give_the_summaries_they_gave_before_the_rig(g1, key):
    """The non-timing fields of summary.json, bit for bit, as the code before the rig wrote them
    (tests/data/before_rig/summaries.json: every shipped scenario, a few on the Python core)."""
    import json

    before = json.loads((SCENARIOS.parent / "tests" / "data" / "before_rig" / "summaries.json").read_text())[key]
    name, _, core = key.partition("@")
    summary = ScenarioRunner(load_scenario(SCENARIOS / f"{name}.toml", [f'core="{core}"'] if core else []),
                             robot=g1).run().summary
    now = json.loads(json.dumps(summary))  # as written: JSON floats round-trip exactly
    added_since = {"planner"}  # summary.json names the planner since the planner issue
    assert now.pop("planner") == "strokes"
    differ = {k: (before.get(k), now.get(k)) for k in set(before) | set(now)
              if not k.startswith("step_time") and before.get(k) != now.get(k)}
    assert not differ and not added_since & set(before)
