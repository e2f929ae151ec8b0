"""How fast a headless run goes: the real-time factor of `bench --json` and its per-part breakdown.

`headless_real_time_factor`: simulated over wall-clock seconds of a 20 s `g1_yaw_90` run through the runner,
metrics included, start-up (loading the robot, building the runner) excluded; the measure of `bench --dynamics`'
kinematic factor. `orbit-teleop bench --headless [--set KEY=VALUE ...] [--python-sim]` prints the factor and where
a step's time goes, by part (perf_counter around each call of the run loop); `--python-sim` runs the simulation
step and the bookkeeping on their Python references whatever the controller's core (the runner before they were
compiled).
"""

from __future__ import annotations

import functools
import time

from app.config.paths import SCENARIOS_DIR as SCENARIOS
from app.config.scenario import load_scenario
from app.runner.run import ScenarioRunner


def _runner(robot: str, seconds: float, overrides: list[str]) -> ScenarioRunner:
    path = SCENARIOS / "g1_yaw_90.toml"
    return ScenarioRunner(load_scenario(path, [f'robot="{robot}"', *overrides, f"duration_s={seconds}"]))


def headless_real_time_factor(robot: str = "g1", seconds: float = 20.0, overrides: list[str] | None = None) -> float:
    runner = _runner(robot, seconds, overrides or [])
    t0 = time.perf_counter()
    runner.run()
    return runner.scenario.duration_s / (time.perf_counter() - t0)


def _timed(obj, name: str, label: str, acc: dict[str, float]) -> None:
    """Wraps `obj.name` so that its calls add their wall-clock time to `acc[label]`."""
    f = getattr(obj, name)

    @functools.wraps(f)
    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            acc[label] = acc.get(label, 0.0) + time.perf_counter() - t0

    setattr(obj, name, timed)


def headless_breakdown(robot: str = "g1", seconds: float = 20.0, overrides: list[str] | None = None,
                       python_sim: bool = False) -> dict:
    """The factor and the ms per step of each part: the controller, the simulation step, the integrated momentum,
    the bookkeeping (turn, CoM drift, all-pairs distance), the errors, and the rest of the loop."""
    runner = _runner(robot, seconds, overrides or [])
    if python_sim:
        from app.runner.metrics import RunBookkeeping
        from app.sim.kinematic import KinematicSimulation

        runner.rig.sim, runner.book = KinematicSimulation(runner.robot), RunBookkeeping(runner.robot, runner.all_pairs)
    acc: dict[str, float] = {}
    _timed(runner.controller, "step", "controller", acc)
    _timed(runner.sim, "step", "sim_step", acc)
    _timed(runner.sim, "integrated_momentum", "integrated_momentum", acc)
    _timed(runner.book, "step", "bookkeeping", acc)
    _timed(runner, "_error", "errors", acc)
    steps = runner.scenario.steps
    t0 = time.perf_counter()
    runner.run()
    wall = time.perf_counter() - t0
    parts = {k: 1e3 * v / steps for k, v in acc.items()}
    parts["rest_of_loop"] = 1e3 * wall / steps - sum(parts.values())
    return {"core": runner.core, "sim_and_bookkeeping": "python" if python_sim else runner.core, "steps": steps,
            "real_time_factor": seconds / wall, "step_ms": 1e3 * wall / steps, "parts_ms": parts,
            "real_time_factor_without_controller": seconds / (wall - acc["controller"])}
