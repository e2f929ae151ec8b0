"""Every shipped scenario, run in full through the headless runner, meets the bounds of the controller issue."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from app.config.scenario import load_scenario
from app.runner.run import ScenarioRunner, write_outputs
from tests.conftest import SCENARIOS

TASK_BOUNDS = {
    "g1_yaw_90": ("final_orientation_error_deg", 0.5),
    "g1_pitch_90": ("final_orientation_error_deg", 0.5),
    "g1_roll_90": ("final_orientation_error_deg", 0.5),
    "g1_vs_pan25_tilt10": ("final_feature_error", 1e-3),
    "g1_vs_pan25_tilt10_rendered": ("final_feature_error", 2e-3),  # measured on the images; dynamic simulation
    "g1_vs_rendered_occlusion": ("final_feature_error", 2e-3),
    "g1_reorient_pitch_180": ("final_orientation_error_deg", 1.0),
    "g1_reorient_roll_180": ("final_orientation_error_deg", 1.0),
    "g1_reorient_yaw_360": ("final_orientation_error_deg", 1.0),
    "g1_reorient_combined": ("final_orientation_error_deg", 1.0),
    "g1_vs_body_turn_180": ("final_feature_error", 1e-3),  # planned (planner = "mpc"); the image task alone: 0.64
}


def check_hard_bounds(s: dict) -> None:
    assert s["max_momentum_residual"] < 1e-9
    assert s["max_integrated_linear_momentum"] < 1e-6
    assert s["max_integrated_angular_momentum"] < 1e-6
    assert s["max_com_drift_m"] < 1e-4
    assert s["min_capsule_distance_m"] >= s["safety_margin_m"] - 1e-3
    assert s["qp_failures"] == 0
    assert s["joint_limit_violations"] == 0
    assert s["velocity_limit_violations"] == 0
    assert s["acceleration_limit_violations"] == 0
    assert s["max_velocity_reversals_per_s"] < 2


@pytest.mark.parametrize("name", sorted(p.stem for p in SCENARIOS.glob("g1_*.toml")))
def test_shipped_scenario_meets_its_bounds(name, g1):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    s = ScenarioRunner(scenario, robot=g1).run().summary
    check_hard_bounds(s)
    if name in TASK_BOUNDS:
        key, bound = TASK_BOUNDS[name]
        assert s[key] < bound, f"{key} = {s[key]}"
    if name == "g1_vs_pan25_tilt10_rendered":
        assert s["dynamic_linear_momentum_drift"] < 1e-6 and s["dynamic_angular_momentum_drift"] < 1e-6
        assert s["camera_frames"] == pytest.approx(15 * scenario.duration_s, abs=2) and s["features_lost_steps"] == 0
    if name == "g1_vs_rendered_occlusion":
        assert s["features_lost"] == ["lost markers: green not found"]
        assert s["features_lost_steps"] == pytest.approx(300, abs=10)  # 3 s at 100 Hz, to a camera frame
    if name.startswith("g1_reorient_"):
        assert s["min_capsule_distance_all_pairs_m"] >= s["safety_margin_m"] - 1e-3  # every pair, not only listed
        assert s["stroke_cycles"] >= 2 and s["time_to_within_1_deg_s"] is not None
        assert s["time_to_within_1_deg_s"] <= 8.0, s["time_to_within_1_deg_s"]  # from rest, to < 1 deg
    if name == "g1_reorient_yaw_360":
        assert s["net_turn_deg"][2] > 340.0, s["net_turn_deg"]  # a full revolution, not standing still
    if name in TASK_BOUNDS:
        pass
    elif name == "g1_vs_optical_axis_90":
        assert s["final_feature_error"] <= 0.5 * s["initial_feature_error"]
    else:
        pytest.fail(f"scenario {name} has no bound in this test: add one")


LARGE_TURNS = [(0, 180, 0), (180, 0, 0), (0, -180, 0), (120, -90, 150), (90, 90, 0), (45, 135, -60)]
SHIPPED_REORIENT = [(0, 180, 0), (180, 0, 0), (120, -90, 150)]  # run in reorient mode by the shipped scenarios


@pytest.mark.parametrize("mode, rpy", [("base_orientation", t) for t in LARGE_TURNS]
                         + [("reorient", t) for t in LARGE_TURNS if t not in SHIPPED_REORIENT])
def test_large_turns_at_the_defaults_within_8_s(mode, rpy, g1):
    """From rest, every gain at its default (the browser's and any scenario's without them): within 1 deg in 8 s."""
    scenario = load_scenario(SCENARIOS / "g1_yaw_90.toml", [f'mode="{mode}"', f"target.base_rpy_deg={list(rpy)}",
                                                           "duration_s=9"])
    s = ScenarioRunner(scenario, robot=g1).run().summary
    check_hard_bounds(s)
    assert s["min_capsule_distance_all_pairs_m"] >= s["safety_margin_m"] - 1e-3
    assert s["time_to_within_1_deg_s"] is not None and s["time_to_within_1_deg_s"] <= 8.0, s["time_to_within_1_deg_s"]


@pytest.mark.parametrize("axis", ["yaw", "pitch", "roll"])
def test_talos_runs_the_orientation_scenarios(axis):
    """Talos's joint ranges stop it short of 90 deg pitch and roll (README): physics and safety still hold."""
    scenario = load_scenario(SCENARIOS / f"g1_{axis}_90.toml", ['robot="talos"', "duration_s=8"])
    s = ScenarioRunner(scenario).run().summary
    assert s["max_momentum_residual"] < 1e-9
    assert s["max_integrated_angular_momentum"] < 1e-6
    assert s["max_com_drift_m"] < 1e-4
    assert s["qp_failures"] == 0
    assert s["joint_limit_violations"] == 0 and s["velocity_limit_violations"] == 0
    assert s["min_capsule_distance_m"] >= s["safety_margin_m"] - 5e-3
    assert s["final_orientation_error_deg"] < 0.75 * s["initial_orientation_error_deg"]


def test_run_command_writes_summary_and_trajectory(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", "run", str(SCENARIOS / "g1_yaw_90.toml"), "--out", str(out),
         "--set", "duration_s=1", "--quiet"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert "g1_yaw_90" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    for key in ("robot", "mode", "controller", "duration_s", "dt", "steps", "final_orientation_error_deg",
                "max_momentum_residual", "max_integrated_linear_momentum", "max_integrated_angular_momentum",
                "max_com_drift_m", "min_capsule_distance_m", "safety_margin_m", "qp_failures",
                "constraint_relaxations", "joint_limit_violations", "velocity_limit_violations",
                "acceleration_limit_violations", "max_velocity_reversals_per_s", "step_time_ms_median",
                "step_time_ms_p99"):
        assert key in summary, key
    traj = np.load(out / "trajectory.npz")
    assert traj["q"].shape == (101, 36) and traj["v"].shape == (101, 35)
    assert len(traj["joint_names"]) == 29
    assert traj["t"][-1] == pytest.approx(1.0)


def test_outputs_are_written_whole_or_not_at_all(tmp_path, g1, monkeypatch):
    scenario = load_scenario(SCENARIOS / "g1_yaw_90.toml", ["duration_s=0.05"])
    result = ScenarioRunner(scenario, robot=g1).run()

    def disk_full(*args, **kwargs):
        raise OSError("No space left on device")

    monkeypatch.setattr(np, "savez_compressed", disk_full)  # fails after summary.json is staged
    with pytest.raises(OSError):
        write_outputs(result, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []  # no staging directory left behind


def test_timed_target_changes_are_applied_at_their_step(tmp_path, g1):
    text = (SCENARIOS / "g1_yaw_90.toml").read_text().replace("duration_s = 20.0", "duration_s = 3.0")
    text = text.replace("[target]", "[[changes]]\nat_s = 1.0\nbase_rpy_deg = [0.0, 0.0, -10.0]\n\n[target]")
    path = tmp_path / "changes.toml"
    path.write_text(text)
    result = ScenarioRunner(load_scenario(path), robot=g1).run()
    err = np.degrees(result.arrays["error"])
    assert err[0] == pytest.approx(90.0)
    assert err[99] < 90.0 - 30.0  # turning toward +90 deg yaw for the first second
    assert err[100] == pytest.approx(10.0 + (90.0 - err[99]), abs=0.5)  # then the target is -10 deg
    assert err[-1] < err[100]
    R0 = ScenarioRunner(load_scenario(path), robot=g1).R0
    np.testing.assert_allclose(result.arrays["R_target"], R0 @ pin.rpy.rpyToMatrix(0.0, 0.0, np.radians(-10.0)))


def test_bench_json_has_the_figures_the_readme_quotes(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "app.cli", "bench", "--json", "--steps", "1000", "--backends", "daqp",
                           "--rounds", "2"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    for key in ("vs_step_ms_median", "orientation_step_ms_median", "placo_orientation_step_ms_median",
                "orientation_ratio_vs_placo", "backend", "split_ms_median"):
        assert key in report, key
    assert report["backend"] == "daqp"
    assert report["orientation_ratio_vs_placo"] == pytest.approx(
        report["orientation_step_ms_median"] / report["placo_orientation_step_ms_median"])
    assert set(report["split_ms_median"]["visual_servoing"]) == {"kinematics", "collision", "tasks", "qp"}
    assert report["backends"]["daqp"]["visual_servoing"]["qp_failures"] == 0
    assert report["ratio_rounds"] == 2 and report["lean_loop"]["orientation_ratio_vs_placo"] > 0
    # issue 12: both cores and PlaCo from the same rounds; the keys without a prefix are the compiled core's
    assert report["core"] == "compiled"
    assert report["machine"]["cpu"] and report["machine"]["cores"] >= 1
    for mode in ("orientation", "vs"):
        assert report[f"compiled_speedup_{mode}"] == pytest.approx(
            report[f"python_{mode}_step_ms_median"] / report[f"{mode}_step_ms_median"])
    assert report["vs_step_over_placo_orientation_step"] == pytest.approx(
        report["vs_step_ms_median"] / report["placo_orientation_step_ms_median"])
    assert 0 < report["solver_share"]["orientation"] < 1
    assert report["headless_real_time_factor"] > 1.0  # a 20 s g1_yaw_90 run through the runner, faster than real time
