"""`orbit-teleop bench --dynamics`: how fast the dynamic simulation and the rendered camera run on this machine.

All figures from one run on one machine: the head camera's frame rate at its resolution (render RGB and depth,
then detect the markers), and the real-time factor (simulated seconds per wall-clock second) of closed-loop
scenario runs, kinematic and dynamic, without and with the rendered camera at its rate. Dynamic runs also say
where a control period's simulation time goes (the kinematic prediction, the servo's once-per-period work, the
physics steps), beside the floor: one MuJoCo RK4 step alone.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pinocchio as pin

from app.bench.machine import machine
from app.config.paths import SCENARIOS_DIR as SCENARIOS
from app.config.scenario import load_scenario
from app.runner.run import ScenarioRunner


def _camera_rate(runner: ScenarioRunner, frames: int) -> dict:
    from app.sim.camera_render import HeadCameraRenderer
    from app.vision.markers import detect_markers

    robot = runner.robot
    renderer = HeadCameraRenderer(robot, runner.world, runner.scenario.board.marker_radius)
    rng = np.random.default_rng(0)
    configs = []
    for _ in range(frames):
        q = robot.q_d.copy()
        q[7:] += rng.normal(scale=0.05, size=robot.n)
        q[3:7] = pin.Quaternion(pin.exp3(rng.normal(scale=0.05, size=3))).coeffs()
        configs.append(q)
    renderer.render(configs[0])  # the first frame compiles shaders
    render_s, detect_s = [], []
    for q in configs:
        t0 = time.perf_counter()
        rgb, depth = renderer.render(q)
        t1 = time.perf_counter()
        detect_markers(rgb, depth, robot.camera)
        detect_s.append(time.perf_counter() - t1)
        render_s.append(t1 - t0)
    renderer.close()
    total = np.array(render_s) + np.array(detect_s)
    return {"resolution": f"{robot.camera.width_px}x{robot.camera.height_px}", "frames": frames,
            "render_ms_median": float(np.median(render_s) * 1e3), "detect_ms_median": float(np.median(detect_s) * 1e3),
            "camera_fps": float(1.0 / np.median(total))}


def _real_time_factor(path, overrides: list[str]) -> dict:
    scenario = load_scenario(path, overrides)
    runner = ScenarioRunner(scenario)
    t0 = time.perf_counter()
    result = runner.run()
    wall = time.perf_counter() - t0
    run = {"scenario": scenario.name, "sim": scenario.sim, "features": scenario.features,
           "simulated_s": scenario.duration_s, "wall_s": wall, "real_time_factor": scenario.duration_s / wall,
           **{k: result.summary[k] for k in ("final_orientation_error_deg", "final_feature_error")
              if k in result.summary}}
    timing = getattr(runner.sim, "timing", None)
    if timing is not None and timing["periods"]:
        n = timing["periods"]
        run["sim_ms_per_period"] = {k.removesuffix("_s"): v / n * 1e3 for k, v in timing.items() if k != "periods"}
        run["control_and_rest_ms_per_period"] = wall / n * 1e3 - sum(run["sim_ms_per_period"].values())
    return run


def _physics_step_floor(robot_name: str, steps: int = 2000) -> dict:
    """One MuJoCo RK4 step alone (no servo), the floor of the dynamic simulation's 1 kHz loop: the median of
    batches of 100 steps from a moving state."""
    import mujoco

    from app.model.robot_model import RobotModel
    from app.sim.dynamic import DynamicSimulation

    robot = RobotModel.load(robot_name)
    sim = DynamicSimulation(robot)
    v = np.zeros(robot.nv)
    v[6:] = np.random.default_rng(0).normal(scale=0.3, size=robot.n)
    sim.reset(robot.q_d, v)
    m, d = sim.model, sim.data
    batches = []
    for _ in range(steps // 100):
        t0 = time.perf_counter()
        for _ in range(100):
            mujoco.mj_step(m, d)
        batches.append((time.perf_counter() - t0) / 100)
    return {"physics_dt": sim.physics_dt, "mj_step_us_median": float(np.median(batches) * 1e6),
            "mj_step_us_min": float(np.min(batches) * 1e6)}


def run_dynamics_benchmark(seconds: float = 10.0, robot: str = "g1", frames: int = 200, log=None,
                           overrides: list[str] | None = None) -> dict:
    """`overrides` (`--set`) apply to every run, before what each run sets (its simulation and features)."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    orientation = SCENARIOS / f"{robot}_yaw_90.toml"
    vs = SCENARIOS / f"{robot}_vs_pan25_tilt10.toml"
    d = [*(overrides or []), f"duration_s={seconds}"]
    log("camera: rendering and detecting markers ...")
    camera = _camera_rate(ScenarioRunner(load_scenario(vs, d)), frames)
    runs = []
    for path, extra in ((orientation, []), (orientation, ['sim="dynamic"']), (vs, ['sim="dynamic"']),
                            (vs, ['sim="dynamic"', 'features="rendered"']), (vs, ['features="rendered"'])):
        log(f"closed loop: {path.stem} {' '.join(extra) or 'kinematic'} ...")
        runs.append(_real_time_factor(path, [*d, *extra]))
    log("physics floor: MuJoCo RK4 steps alone ...")
    report = {"robot": robot, "machine": machine(), "camera": camera, "runs": runs,
              "physics_floor": _physics_step_floor(robot)}
    _print_table(report)
    return report


def _print_table(r: dict) -> None:
    c = r["camera"]
    lines = [f"head camera {c['resolution']}: {c['camera_fps']:.0f} frames/s (render {c['render_ms_median']:.1f} ms, "
             f"detect {c['detect_ms_median']:.1f} ms, median of {c['frames']})",
             f"{'scenario':<22}{'sim':<11}{'features':<11}{'x real time':>12}"]
    for run in r["runs"]:
        lines.append(f"{run['scenario']:<22}{run['sim']:<11}{run['features']:<11}{run['real_time_factor']:>12.1f}")
    for run in r["runs"]:
        if "sim_ms_per_period" in run:
            parts = ", ".join(f"{k} {v:.3f}" for k, v in run["sim_ms_per_period"].items())
            lines.append(f"{run['scenario']} {run['sim']} {run['features']}: per control period (ms) {parts}, "
                         f"controller and the rest {run['control_and_rest_ms_per_period']:.3f}")
    f = r["physics_floor"]
    lines.append(f"one MuJoCo RK4 step alone: {f['mj_step_us_median']:.1f} us median (min {f['mj_step_us_min']:.1f}), "
                 f"physics_dt {f['physics_dt']} s; machine: {r['machine']['cpu']}, {r['machine']['cores']} cores")
    print("\n".join(lines), file=sys.stderr)
