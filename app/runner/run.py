"""Run a scenario headless: controller, kinematic simulation, target changes, and the figures of the run."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from app.config.controller import is_orientation
from app.config.errors import ConfigError
from app.config.robot import CameraConfig
from app.config.scenario import Scenario, Target
from app.control.factory import make_controller
from app.model.camera import FeatureMeasurement
from app.model.capsules import CapsuleSet, non_adjacent_pairs
from app.model.robot_model import RobotModel
from app.record.records import StepRecord
from app.runner.metrics import (
    limit_excess,
    limit_violations,
    make_bookkeeping,
    max_reversals_in_window,
    velocity_reversals_per_s,
)
from app.sim.factory import make_feature_source, make_simulation
from app.sim.world import BoardWorld, desired_features_from_rotation


@dataclass
class RunResult:
    summary: dict
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    joint_names: list[str]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


class ScenarioRunner:
    """Sets up robot, world and controller for a scenario; `run()` steps it to the end.

    The whole setup (robot, board, targets) is validated in the constructor, so a bad scenario fails before
    anything runs or is written.
    """

    def __init__(self, scenario: Scenario, robot: RobotModel | None = None):
        self.scenario = scenario
        self.robot = robot or RobotModel.load(scenario.robot)
        cfg = self.robot.config
        self.capsules = CapsuleSet(self.robot.model, cfg.capsules, cfg.pairs)
        self.all_pairs = CapsuleSet(self.robot.model, cfg.capsules, non_adjacent_pairs(self.robot))
        self.core = scenario.core  # the simulation step and the bookkeeping follow the controller's core
        self.book = make_bookkeeping(self.robot, self.all_pairs, self.core)
        self.sim = make_simulation(scenario.sim, self.robot, scenario.physics_dt, self.core)
        self.controller = make_controller(
            scenario.controller, self.robot, self.capsules, scenario.settings, scenario.mode
        )
        self.q0 = self.robot.q_d.copy()
        self.world = BoardWorld(self.robot, scenario.board.distance_m, scenario.board.size_m, self.q0)
        self.oMc0, self.R0, self.board = self.world.oMc0, self.world.R0, self.world.corners
        self.camera = make_feature_source(scenario.features, self.robot, self.world, scenario)
        if scenario.mode == "visual_servoing":
            key = "board"
            check_features_in_image(self.features(self.q0).s, self.robot.camera, scenario.image_margin_px, key,
                                    scenario.source)
        self.targets = [(0, self._resolve(scenario.target, "target"))]
        for i, change in enumerate(scenario.changes):
            step = round(change.at_s / scenario.dt)
            self.targets.append((step, self._resolve(change.target, f"changes[{i}]")))
        self.waypoints = {}  # turns beyond 180 deg about one axis: intermediate targets, by target
        if is_orientation(scenario.mode):
            from app.control.reorient import orientation_waypoints

            for (_, R), t in zip(self.targets, [scenario.target, *(c.target for c in scenario.changes)], strict=True):
                self.waypoints[id(R)] = orientation_waypoints(self.world.R0, t.base_rpy)

    def _resolve(self, target: Target, key: str):
        return resolve_target(self.scenario, self.world, target, key)

    def features(self, q: np.ndarray) -> FeatureMeasurement:
        """The board's corners projected at `q` (the ground truth; the controller may see rendered ones)."""
        return self.world.features(q)

    def apply_target(self, target) -> None:
        """Hand the controller a target of `self.targets` (with its waypoints, for a turn beyond 180 deg)."""
        self.target = target
        if is_orientation(self.scenario.mode):
            waypoints = self.waypoints.get(id(target), [])
            if waypoints:
                self.controller.set_orientation_target(target, waypoints)
            else:
                self.controller.set_orientation_target(target)
        else:
            self.controller.set_feature_target(target)

    def run(self, progress: Callable[[int, int], None] | None = None,
            observer: Callable[[StepRecord], None] | None = None) -> RunResult:
        """Steps the scenario to its end; `observer` (a recorder) gets every step's record."""
        sc, robot, sim = self.scenario, self.robot, self.sim
        dt, steps = sc.dt, sc.steps
        vs = sc.mode == "visual_servoing"
        q = self.q0.copy()
        sim.reset(q)
        dynamic = sc.sim == "dynamic"
        camera = self.camera
        camera.reset()
        features = camera.measure(q, 0.0) if vs else None
        self.controller.reset(q, features)
        changes = dict(self.targets)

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
        self.target = self.R0 if not vs else features.s
        err[0] = self._error(q, features)
        if vs:
            s_hist[0] = features.s
        for k in range(steps):
            if k in changes:
                self.apply_target(changes[k])
                err[k] = self._error(q, features)  # the error the controller acts on at this step
            t0 = time.perf_counter()
            res = self.controller.step(q, features) if vs else self.controller.step(q)
            step_time[k] = time.perf_counter() - t0
            for part, seconds in res.timing.items():
                if part not in parts:
                    parts[part] = np.zeros(steps)
                parts[part][k] = seconds
            q_next, v_real = sim.step(q, res.v, dt)
            h_steps[k] = h = sim.integrated_momentum(q, q_next, dt)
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
            qs[k + 1], vs_real[k + 1] = q, v_real
            if vs:
                if not res.features_visible:
                    lost_steps += 1
                    lost_messages.add(camera.message)
                features = camera.measure(q, (k + 1) * dt)
                s_hist[k + 1] = features.s
            err[k + 1] = self._error(q, features)
            if observer is not None:
                observer(self._record(k + 1, q, v_real, res, np.linalg.norm(h), features, err[k + 1]))
            if progress is not None:
                progress(k + 1, steps)

        t = np.arange(T) * dt
        lin, ang = np.linalg.norm(h_steps[:, :3], axis=1), np.linalg.norm(h_steps[:, 3:], axis=1)
        summary = {
            "scenario": sc.name,
            "robot": robot.config.name,
            "mode": sc.mode,
            "controller": sc.controller,
            "core": self.core,
            "sim": sc.sim,
            "features": sc.features if vs else None,
            "solver": sc.settings.solver if sc.controller == "hierarchy" else "placo",
            "duration_s": sc.duration_s,
            "dt": dt,
            "steps": steps,
        }
        if vs:
            summary["initial_feature_error"] = float(err[0])
            summary["final_feature_error"] = float(err[-1])
            if sc.features == "rendered":
                summary["final_feature_error_projected"] = float(np.linalg.norm(self.features(q).s - self.target))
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
        plan = getattr(self.controller, "plan", None)
        if plan is not None and not vs:
            summary["strokes"] = list(plan.strokes)
            summary["stroke_cycles"] = plan.cycles_done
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
            arrays["s_d"] = np.asarray(self.targets[-1][1])
            arrays["board"] = self.board
        else:
            arrays["R_target"] = np.asarray(self.targets[-1][1])
        return RunResult(summary, t, qs, vs_real, list(robot.joint_names), arrays)

    def _record(self, k: int, q, v, res, h_norm: float, features, err: float) -> StepRecord:
        vs = self.scenario.mode == "visual_servoing"
        return StepRecord(
            step=k, t=k * self.scenario.dt, q=q.tolist(), v=v.tolist(), mode=self.scenario.mode, run_state="running",
            qp_status=res.status, orientation_error=float("inf") if vs else err, feature_error=err if vs else 0.0,
            momentum_norm=float(h_norm), momentum_residual=res.momentum_residual, min_distance=res.min_distance,
            step_ms=1e3 * sum(res.timing.values()), relaxed=list(res.relaxed),
            active_pairs=self.controller.active_pairs(),
            goal_rpy=None if vs else pin.rpy.matrixToRpy(self.target).tolist(),
            s=features.s.tolist() if vs else None, s_goal=np.asarray(self.target).tolist() if vs else None,
            sim=self.scenario.sim, camera_message=self.camera.message,
            prediction_gap=self.sim.prediction_gap() if self.scenario.sim == "dynamic" else 0.0,
            q_pred=self.sim.q_pred.tolist() if self.scenario.sim == "dynamic" else None,
        )

    def _error(self, q: np.ndarray, features: FeatureMeasurement | None) -> float:
        """Error to the target in force: orientation angle (rad) or feature error norm."""
        if is_orientation(self.scenario.mode):
            return self.book.orientation_error(q, self.target)
        return float(np.linalg.norm(features.s - self.target))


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


def check_features_in_image(s: np.ndarray, camera: CameraConfig, margin_px: float, key: str, source=None) -> None:
    if 2.0 * margin_px >= min(camera.width_px, camera.height_px):
        raise ConfigError("image_margin_px", f"{margin_px:g} px leaves no image inside a {camera.width_px} x "
                                             f"{camera.height_px} camera", source)
    inside = camera.in_image(s, margin_px)
    if not np.all(inside):
        uv = camera.to_pixels(s)[int(np.argmin(inside))]
        raise ConfigError(
            key,
            f"feature at ({uv[0]:.1f}, {uv[1]:.1f}) px is outside the {camera.width_px} x {camera.height_px} image "
            f"with a {margin_px:g} px margin",
            source,
        )


def resolve_target(scenario: Scenario, world: BoardWorld, target: Target, key: str):
    """Orientation targets -> world rotation; VS targets -> desired features (validated inside the image)."""
    camera = world.robot.camera
    if is_orientation(scenario.mode):
        return world.R0 @ pin.rpy.rpyToMatrix(*target.base_rpy)
    if target.desired_camera_rpy is not None:
        s_d = desired_features_from_rotation(world.oMc0, world.corners, target.desired_camera_rpy, camera)
        key = f"{key}.desired_camera_rpy_deg"
    else:
        s_d = target.desired_image_points
        key = f"{key}.desired_image_points"
    check_features_in_image(s_d, camera, scenario.image_margin_px, key, scenario.source)
    return s_d
