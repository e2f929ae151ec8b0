"""The planner in the rig (planner = "mpc"): a run through `orbit-teleop run`, a late or failed solve that falls
back and says so, a changed target that re-plans at once, the scenario key's checks, and "none"."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest

from app.cli import main as cli_main
from app.config.errors import ConfigError
from app.config.scenario import load_scenario
from app.planner.closed_loop import PlanningController, PlanSource
from app.rig import Rig, scenario_goals

BASE = "sweeps/bases/g1_base_orientation.toml"
# A short horizon: each solve a few milliseconds.
FAST = ['planner="mpc"', "mpc.horizon_s=1.5", "mpc.max_iterations=20", "mpc.warm_iterations=3"]


class Scripted(PlanSource):
    """A plan source that spoils chosen requests (by their count from 1): "failed" plans, or "late": a planner
    that stays busy, its plan never back, until `release`."""

    deterministic = False  # asked once a step (`poll`), as a live source: its plans come the step after

    def __init__(self, inner, spoiled: dict[int, str]):
        self.inner, self.spoiled, self.requests = inner, spoiled, 0
        self.busy = False

    def reset(self) -> None:
        self.inner.reset()

    def request(self, req, urgent: bool = False) -> None:
        self.requests += 1
        self.inner.request(req)
        self.busy = self.spoiled.get(self.requests) == "late"

    def release(self) -> None:
        self.busy = False

    def take(self):
        plan = self.inner.take()
        if plan is None or self.busy:
            return None
        return dataclasses.replace(plan, status="failed") if self.spoiled.get(self.requests) == "failed" else plan


def _rig(*overrides: str) -> Rig:
    scenario = load_scenario(BASE, [*FAST, "duration_s=3.0", "target.base_rpy_deg=[80.0, 0.0, 0.0]", *overrides])
    rig = Rig(scenario)
    assert isinstance(rig.controller, PlanningController)
    return rig


def _start(rig: Rig) -> None:
    goal = scenario_goals(rig.scenario, rig.world)[0][1]
    rig.set_goal(goal.value, goal.waypoints)


@pytest.mark.parametrize("how", ["failed", "late"])
def test_a_failed_or_late_solve_keeps_the_plan_then_falls_back_to_the_strokes(how):
    rig = _rig()
    c = rig.controller
    # failed: requests 2-5 of every 10 steps; late: request 2, whose plan does not come for 4 periods
    c.source = Scripted(c.source, {k: how for k in (range(2, 6) if how == "failed" else [2])})
    _start(rig)
    seen = []
    for _ in range(80):
        rig.step()
        s = c.status
        seen.append((s.state, s.reason, s.plan_age))
        if c.late == 4:
            c.source.release()
    # the state a step after each period's request (its plan comes then); a late one is known late a period on
    per_period = seen[11 if how == "late" else 1::10]
    assert per_period[0] == ("tracking", "", 0)
    assert per_period[1:4] == [("stale", how, 1), ("stale", how, 2), ("stale", how, 3)]
    assert per_period[4][:2] == ("fallback", how)  # beyond max_plan_age = 3: today's strokes run
    assert per_period[5] == ("tracking", "", 0)  # the next solve that succeeds is tracked again
    summary = c.planner_summary()
    # a late plan's request is sent again as soon as the planner is free (the step after the release), and its
    # plan taken the step after that
    assert summary["planner_steps"]["fallback"] == (10 if how == "failed" else 2)
    assert summary["planner_steps"]["stale"] == 30
    assert (summary["planner_late"] == 4) == (how == "late")
    assert (summary["planner_statuses"].get("failed", 0) == 4) == (how == "failed")


class Frozen(Scripted):
    """Plans that hold the joints where each starts: they track, and the base goes nowhere."""

    deterministic = True  # each plan in the step that asks for it, as headless

    def take(self):
        plan = self.inner.take()
        if plan is None:
            return None
        held = np.repeat(plan.xs[:1], len(plan.xs), axis=0)
        held[:, 3 + plan.m:] = 0.0
        return dataclasses.replace(plan, xs=held, us=np.zeros_like(plan.us), K=None)


def test_plans_that_make_no_progress_are_planned_afresh_then_handed_to_the_strokes():
    rig = _rig("mpc.stall_s=0.5")
    c = rig.controller
    c.source = Frozen(c.source, {})
    _start(rig)

    def angle() -> float:
        return np.linalg.norm(pin.log3(pin.Quaternion(rig.q[3:7]).matrix().T @ c._goal))

    first = angle()
    stalls = {}  # stall count -> (step, solves so far, angle)
    for k in range(250):
        rig.step()
        stalls.setdefault(c.stalls, (k, len(c.solve_times), angle()))
        if c.stalls < 2:
            assert c.status.state == "tracking" and angle() > first - 0.02
    (k1, solves1, _), (k2, solves2, at_stall) = stalls[1], stalls[2]
    assert 50 <= k1 <= 60 and k1 + 50 <= k2 <= k1 + 60  # each time 0.5 s without 0.02 rad of progress
    assert solves1 == stalls[0][1] + k1 // 10 + 1  # planned afresh at once, not at the next period
    assert (c.status.state, c.status.reason, c.stalls) == ("fallback", "stalled", 2)
    assert len(c.solve_times) == solves2  # no more solves for this target
    assert angle() < at_stall - np.radians(10.0)  # the strokes turn it
    assert c.planner_summary()["planner_stalls"] == 2


def test_a_changed_target_replans_at_once():
    rig = _rig()
    c = rig.controller
    _start(rig)
    for _ in range(25):
        rig.step()
    solves = len(c.solve_times)
    goal = rig.world.R0 @ pin.exp3(np.radians(60.0) * np.array([0.0, -1.0, 0.0]))  # another turn entirely
    rig.set_goal(goal)
    rig.step()
    assert len(c.solve_times) == solves + 1  # step 25 is not a multiple of replan_steps: solved for the change
    assert np.allclose(c.tracker.plan.R_goal, goal) and c.tracker.plan.t0 == pytest.approx(0.25)
    assert c.status.state == "tracking"


def test_a_run_with_the_planner_through_the_command_line(tmp_path):
    out = tmp_path / "run"
    sets = [*FAST, "duration_s=2.5", "target.base_rpy_deg=[0.0, 0.0, 60.0]", 'core="python"']
    assert cli_main(["run", BASE, *(a for s in sets for a in ("--set", s)), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["final_orientation_error_deg"] < 1.0
    assert max(s["max_integrated_angular_momentum"], s["max_integrated_linear_momentum"]) <= 1e-6
    assert s["joint_limit_violations"] == s["velocity_limit_violations"] == s["acceleration_limit_violations"] == 0
    assert s["min_capsule_distance_all_pairs_m"] >= s["safety_margin_m"] - 1e-3


def test_the_summary_carries_the_solve_statistics(tmp_path):
    out = tmp_path / "run"
    sets = [*FAST, "duration_s=0.5", "target.base_rpy_deg=[0.0, 0.0, 30.0]"]
    assert cli_main(["run", BASE, *(a for s in sets for a in ("--set", s)), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    tracked = s["planner_steps"]["tracking"]  # then the one-shot task finishes: no more solves
    assert s["planner"] == "mpc" and 0 < tracked < s["steps"]
    assert s["planner_solves"] == -(-tracked // 10) and s["planner_statuses"] == {"ok": s["planner_solves"]}
    assert sum(s["planner_steps"].values()) == s["steps"]  # every step in one state, the finish's too
    assert s["planner_solve_ms_median"] > 0.0 and s["planner_iterations_max"] <= 20


def test_planner_key_is_checked_naming_it():
    cases = {'planner="mpc", controller="placo"': "planner", 'planner="fast"': "planner", "mpc.knots=3": "mpc.knots",
             'mpc.model="gpu"': "mpc.model", "mpc.max_plan_age=-1": "mpc.max_plan_age"}
    for text, key in cases.items():
        with pytest.raises(ConfigError) as e:
            load_scenario(BASE, [part.strip() for part in text.split(", ")])
        assert e.value.key == key
    assert load_scenario("scenarios/g1_vs_pan25_tilt10.toml", ['planner="mpc"']).planner == "mpc"  # image targets
    assert load_scenario(BASE).planner == "strokes"


def test_planner_none_runs_the_one_shot_task_alone():
    scenario = load_scenario("scenarios/g1_reorient_pitch_180.toml", ['planner="none"', "duration_s=1.0"])
    rig = Rig(scenario)
    goal = scenario_goals(scenario, rig.world)[0][1]
    rig.set_goal(goal.value, goal.waypoints)
    for _ in range(100):
        rig.step()
        assert not rig.controller.stroking
    assert rig.controller.plan.strokes == []


def test_bench_mpc_reports_the_solves_per_replan(capsys):
    sets = ["duration_s=0.4", "mpc.horizon_s=1.5", "mpc.max_iterations=20", "mpc.warm_iterations=3"]
    assert cli_main(["bench", "--mpc", "--json", "--no-browser", "--seconds", "3",
                     *(a for s in sets for a in ("--set", s))]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["runs"]) == {"pitch_180", "roll_180", "+x_90"}
    assert report["replans"] == sum(r["replans"] for r in report["runs"].values()) >= 3
    assert 0.0 < report["solve_ms_median"] <= report["solve_ms_p99"] <= report["solve_ms_max"]
    assert 1 <= report["iterations_median"] <= 20
    live = report["live"]  # the planner beside the 1 kHz loop: a target change every 0.6 s of the 3 s
    assert live["changes"] == len(live["switch_ms"]) == 5 and not live["browser"]
    assert 0.0 < live["switch_ms_median"] <= live["switch_ms_p95"] <= live["switch_ms_max"]
    assert live["replans"] > 5 and live["loop"]["dt_ms"] == 1.0 and live["loop"]["steps"] > 3_000
    assert live["turn_180_s"] > 1.0  # then a half turn, live, to within 1 deg (simulated seconds)
    assert cli_main(["bench", "--mpc", "--loop"]) == 2
    assert "--mpc: one benchmark at a time: --loop is given too" in capsys.readouterr().err
    for args, named in ((["--robot", "talos"], "--robot"), (["--rounds", "2"], "--rounds"),
                        (["--seconds", "0.5"], "--seconds"), (["--set", 'planner="strokes"'], "--set planner"),
                        (["--set", "mpc.finish_angle=3.2"], "no replan")):
        assert cli_main(["bench", "--mpc", *args]) == 2, args
        assert named in capsys.readouterr().err, args


def test_a_recorded_mpc_run_re_runs_bit_for_bit(tmp_path):
    """Headless, the plans are solved in the step: the same solves again on replay, the same steps."""
    from app.record.mcap_file import read_recording
    from app.verify import verify

    sets = [*FAST, "duration_s=1.0", "target.base_rpy_deg=[0.0, 0.0, 120.0]"]
    rec = tmp_path / "mpc.mcap"
    assert cli_main(["run", BASE, *(a for s in sets for a in ("--set", s)), "--record", str(rec),
                     "--out", str(tmp_path / "run")]) == 0
    result = verify(read_recording(rec))
    assert result.identical and result.steps_replayed == 100, result.describe()


def test_the_sweep_report_never_hides_an_unreached_attitude():
    from app.bench.mpc import summarize

    def run(t):
        return {"time_to_within_1_deg_s": t, "min_capsule_distance_all_pairs_m": 0.0295, "joint_limit_violations": 0,
                "velocity_limit_violations": 0, "acceleration_limit_violations": 0,
                "max_integrated_angular_momentum": 1e-11, "max_integrated_linear_momentum": 1e-12}

    times = [(1.0, 2.0), (2.0, 2.0), (3.0, None), (None, None), (2.5, 2.0)] + [(1.0, 1.0)] * 15
    out = summarize([{"name": str(k), "mpc": run(a), "strokes": run(b)} for k, (a, b) in enumerate(times)])
    assert out["mpc"]["reached"] == 19 and out["mpc"]["worst_s"] == float("inf")
    assert out["mpc"]["p95_s"] == float("inf") and out["mpc"]["median_s"] == 1.0
    assert out["ratio"]["worst"] == 1.25 and out["ratio"]["slower_than_1.1"] == 1
    assert out["ratio"]["reached_by_neither"] == 1 and out["ratio"]["reached_by_mpc_only"] == 1
    assert not out["bounds"]["worst_s <= 6.5"]["met"] and out["bounds"]["median_s <= 4.0"]["met"]
    none_by_strokes = summarize([{"name": "a", "mpc": run(3.0), "strokes": run(None)}])
    assert none_by_strokes["ratio"]["reached_by_mpc_only"] == 1 and none_by_strokes["ratio"]["worst_attitude"] is None
