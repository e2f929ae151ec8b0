"""Run a scenario headless: its rig stepped to the end, the target changes at their steps, and the figures of the
run."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.config.scenario import Scenario
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.model.robot_model import RobotModel
from app.record.records import StepRecord
from app.rig import Rig, check_features_in_image, scenario_goals
from app.runner.metrics import (
    limit_excess,
    limit_violations,
    make_bookkeeping,
    max_reversals_in_window,
    velocity_reversals_per_s,
)


@dataclass
class RunResult:
    summary: dict
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    joint_names: list[str]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


class ScenarioRunner:
    """A scenario's rig (`app.rig`) stepped to the end, with the figures of the run.

    The whole setup (robot, board, targets) is validated in the constructor, so a bad scenario fails before
    anything runs or is written.
    """

    def __init__(self, scenario: Scenario, robot: RobotModel | None = None):
        self.scenario = scenario
        self.rig = Rig(scenario, robot)
        self.robot = robot = self.rig.robot
        cfg = robot.config
        self.all_pairs = CapsuleSet(robot.model, cfg.capsules, non_adjacent_pairs(robot))
        self.core = scenario.core  # the simulation step and the bookkeeping follow the controller's core
        self.book = make_bookkeeping(robot, self.all_pairs, self.core)
        self.world = self.rig.world
        self.q0 = robot.q_d.copy()
        self.R0, self.board = self.world.R0, self.world.corners
        if scenario.mode == "visual_servoing":
            check_features_in_image(self.world.features(self.q0).s, robot.camera, scenario.image_margin_px, "board",
                                    scenario.source)
        self.goals = scenario_goals(scenario, self.world)

    @property
    def controller(self):
        return self.rig.controller

    @property
    def sim(self):
        return self.rig.sim

    @property
    def camera(self):
        return self.rig.camera

    def run(self, progress: Callable[[int, int], None] | None = None,
            observer: Callable[[StepRecord], None] | None = None) -> RunResult:
        """Steps the scenario to its end; `observer` (a recorder) gets every step's record."""
        sc, robot, rig = self.scenario, self.robot, self.rig
        dt, steps = sc.dt, sc.steps
        vs = sc.mode == "visual_servoing"
        dynamic = sc.sim == "dynamic"
        rig.reset()
        sim, camera = rig.sim, rig.camera
        q = rig.q
        changes = dict(self.goals)

        T = steps + 1
        qs, vs_real = np.zeros((T, robot.nq)), np.zeros((T, robot.nv))
        qs[0] = q
        q_cmd, v_cmd = (qs.copy(), vs_real.copy()) if dynamic else (qs, vs_real)  # what the controller commanded
        err = np.zeros(T)
        step_time = np.zeros(steps)
        parts: dict[str, np.ndarray] = {}
        residual = np.zeros(steps)
        h_steps = np.zeros((steps, 6))  # the momentum each integrated step carries, [linear; angular]
        min_dist = np.full(steps, np.inf)
        status_counts: dict[str, int] = {}
        relaxations: dict[str, int] = {}
        level2_failures = 0
        s_hist = np.zeros((T, 4, 2)) if vs else None
        book = self.book
        book.reset(q)
        h0 = sim.momentum() if dynamic else np.zeros(6)
        drift = np.zeros(2)
        gap = np.zeros(T)
        lost_steps = 0
        lost_messages: set[str] = set()
        err[0] = self._error()
        if vs:
            s_hist[0] = rig.features.s
        for k in range(steps):
            if k in changes:
                goal = changes[k]
                rig.set_goal(goal.value, goal.waypoints)
                err[k] = self._error()  # the error the controller acts on at this step
            res = rig.step()
            step_time[k] = rig.controller_seconds
            for part, seconds in res.timing.items():
                if part not in parts:
                    parts[part] = np.zeros(steps)
                parts[part][k] = seconds
            q_next = rig.q
            h_steps[k] = h = rig.h
            if dynamic:
                drift = np.maximum(drift, [np.linalg.norm(h[:3] - h0[:3]), np.linalg.norm(h[3:] - h0[3:])])
                gap[k + 1] = sim.prediction_gap()
                q_cmd[k + 1], v_cmd[k + 1] = sim.q_pred, res.v
            residual[k] = res.momentum_residual
            min_dist[k] = res.min_distance
            status_counts[res.status] = status_counts.get(res.status, 0) + 1
            level2_failures += int(res.level2_failed)
            for name in res.relaxed:
                relaxations[name] = relaxations.get(name, 0) + 1
            book.step(q, q_next)  # net turn, CoM drift, every non-adjacent pair's distance at q_next
            q = q_next
            qs[k + 1], vs_real[k + 1] = q, rig.v
            if vs:
                if not res.features_visible:
                    lost_steps += 1
                    lost_messages.add(camera.message)  # what the camera said of the features this step used
                s_hist[k + 1] = rig.features.s
            err[k + 1] = self._error()
            if observer is not None:
                observer(rig.step_record())
            if progress is not None:
                progress(k + 1, steps)

        t = np.arange(T) * dt
        lin, ang = np.linalg.norm(h_steps[:, :3], axis=1), np.linalg.norm(h_steps[:, 3:], axis=1)
        summary = {
            "scenario": sc.name,
            "robot": robot.config.name,
            "mode": sc.mode,
            "controller": sc.controller,
            "planner": sc.planner,
            "core": self.core,
            "sim": sc.sim,
            "features": sc.features if vs else None,
            "solver": sc.settings.solver if sc.controller == "hierarchy" else "placo",
            "duration_s": sc.duration_s,
            "dt": dt,
            "steps": steps,
        }
        target = self.goals[-1][1].value
        if vs:
            summary["initial_feature_error"] = float(err[0])
            summary["final_feature_error"] = float(err[-1])
            if sc.features == "rendered":
                summary["final_feature_error_projected"] = float(np.linalg.norm(self.world.features(q).s - target))
                summary["camera_frames"] = camera.frames
                summary["features_lost_steps"] = lost_steps
                summary["features_lost"] = sorted(m for m in lost_messages if m)
        else:
            summary["initial_orientation_error_deg"] = float(np.degrees(err[0]))
            summary["final_orientation_error_deg"] = float(np.degrees(err[-1]))
            outside = np.flatnonzero(err >= np.radians(1.0))
            summary["time_to_within_1_deg_s"] = (float((outside[-1] + 1) * dt) if len(outside) else 0.0) \
                if err[-1] < np.radians(1.0) else None
        summary.update(
            {
                "max_momentum_residual": float(residual.max(initial=0.0)),
                "max_integrated_linear_momentum": float(lin.max(initial=0.0)),
                "max_integrated_angular_momentum": float(ang.max(initial=0.0)),
                "max_com_drift_m": float(book.com_drift),
                "min_capsule_distance_m": float(min_dist.min(initial=np.inf)),
                "min_capsule_distance_all_pairs_m": float(book.min_all_pairs),
                "net_turn_deg": np.degrees(book.turn).tolist(),
                "safety_margin_m": sc.settings.d_s,
                "qp_failures": status_counts.get("qp_failed", 0),
                "constraint_relaxations": int(sum(relaxations.values())),
                "relaxed_constraints": relaxations,
                "level2_failures": level2_failures,
                "hold_steps": status_counts.get("hold", 0),
                **limit_violations(robot, q_cmd, v_cmd, dt),
                "max_velocity_reversals_per_s": velocity_reversals_per_s(vs_real[:, 6:], dt),
                "max_velocity_reversals_in_1s": max_reversals_in_window(vs_real[:, 6:], dt),
                "step_time_ms_median": float(np.median(step_time) * 1e3),
                "step_time_ms_p99": float(np.percentile(step_time, 99) * 1e3),
            }
        )
        plan = getattr(rig.controller, "plan", None)
        if plan is not None and not vs:
            summary["strokes"] = list(plan.strokes)
            summary["stroke_cycles"] = plan.cycles_done
        planner_summary = getattr(rig.controller, "planner_summary", None)
        if planner_summary is not None:
            summary.update(planner_summary())
        if dynamic:
            summary["dynamic_linear_momentum_drift"] = float(drift[0])
            summary["dynamic_angular_momentum_drift"] = float(drift[1])
            summary["kinematic_dynamic_gap_deg"] = float(np.degrees(gap[-1]))
            summary["max_kinematic_dynamic_gap_deg"] = float(np.degrees(gap.max()))
            summary.update(limit_excess(robot, qs, vs_real, dt))
        arrays = {"error": err, "step_time_s": step_time, "min_distance_m": min_dist,
                  **({"kinematic_dynamic_gap": gap} if dynamic else {}),
                  "momentum_residual": residual, **{f"step_time_{p}_s": a for p, a in parts.items()}}
        if vs:
            arrays["s"] = s_hist
            arrays["s_d"] = np.asarray(target)
            arrays["board"] = self.board
        else:
            arrays["R_target"] = np.asarray(target)
        return RunResult(summary, t, qs, vs_real, list(robot.joint_names), arrays)

    def _error(self) -> float:
        """Error to the goal in force: orientation angle (rad) or feature error norm (the rig's, as recorded)."""
        return self.rig.error()


def write_outputs(result: RunResult, out_dir: Path) -> None:
    """Write `summary.json` and `trajectory.npz` into `out_dir` atomically: both files appear, or neither."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        with open(staging / "summary.json", "w") as f:
            json.dump(result.summary, f, indent=2, sort_keys=False)
            f.write("\n")
        np.savez_compressed(
            staging / "trajectory.npz",
            t=result.t,
            q=result.q,
            v=result.v,
            joint_names=np.array(result.joint_names),
            **result.arrays,
        )
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in ("summary.json", "trajectory.npz"):
            os.replace(staging / name, out_dir / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
