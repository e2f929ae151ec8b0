"""`orbit-teleop bench`: the control step on one machine, in one run, split by part and by QP back-end.

Every figure is a median or p99 over closed-loop steps of the shipped scenarios (kinematic simulation), so that
the QPs are the ones a real run solves. Comparisons (back-ends, PlaCo) are made in the same process, back to
back, and reported as ratios.
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

from app.config.errors import ConfigError
from app.config.robot import load_robot_config
from app.config.scenario import load_scenario
from app.control.qp import benchmark_backends
from app.runner.run import ScenarioRunner

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
PARTS = ("kinematics", "collision", "tasks", "qp")


def _measure(path: Path, steps: int, overrides: list[str]) -> dict:
    scenario = load_scenario(path, [*overrides, f"duration_s={steps * 0.01}", "dt=0.01"])
    runner = ScenarioRunner(scenario)
    result = runner.run()
    a, s = result.arrays, result.summary
    out = {
        "step_ms_median": float(np.median(a["step_time_s"]) * 1e3),
        "step_ms_p99": float(np.percentile(a["step_time_s"], 99) * 1e3),
        "qp_failures": s["qp_failures"],
        "constraint_relaxations": s["constraint_relaxations"],
        "steps": s["steps"],
    }
    for part in PARTS:
        key = f"step_time_{part}_s"
        if key in a:
            out[f"{part}_ms_median"] = float(np.median(a[key]) * 1e3)
            out[f"{part}_ms_p99"] = float(np.percentile(a[key], 99) * 1e3)
    return out


def run_benchmark(steps: int = 1500, robot: str = "g1", backends: list[str] | None = None, log=None) -> dict:
    """The shipped G1 yaw 90 and VS pan 25 + tilt 10 scenarios, run on `robot`, per back-end, then PlaCo."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if steps < 1000:
        raise ConfigError("--steps", f"at least 1000 steps per measurement, got {steps}")
    known = benchmark_backends()
    backends = backends or known
    for name in backends:
        if name not in known:
            raise ConfigError("--backends", f"unknown QP back-end {name!r} (installed: {', '.join(known)})")
    load_robot_config(robot)  # an unknown robot fails here, before anything runs
    orientation = SCENARIOS / "g1_yaw_90.toml"
    vs = SCENARIOS / "g1_vs_pan25_tilt10.toml"
    on_robot = f'robot="{robot}"'
    per_backend: dict[str, dict] = {}
    for name in backends:
        log(f"bench: {name}: orientation ...")
        o = _measure(orientation, steps, [on_robot, f'solver="{name}"'])
        log(f"bench: {name}: visual servoing ...")
        v = _measure(vs, steps, [on_robot, f'solver="{name}"'])
        per_backend[name] = {"orientation": o, "visual_servoing": v}
        log(f"bench: {name}: orientation {o['step_ms_median']:.3f} ms, VS {v['step_ms_median']:.3f} ms (median)")
    log("bench: PlaCo baseline, orientation ...")
    t0 = time.perf_counter()
    placo = _measure(orientation, steps, [on_robot, 'controller="placo"'])
    log(f"bench: placo {placo['step_ms_median']:.3f} ms ({time.perf_counter() - t0:.1f} s with loading)")

    clean = {n: r for n, r in per_backend.items()
             if r["visual_servoing"]["qp_failures"] == 0 and r["orientation"]["qp_failures"] == 0}
    fastest = min(clean or per_backend, key=lambda n: per_backend[n]["visual_servoing"]["step_ms_median"])
    best = per_backend[fastest]
    report = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "robot": robot,
        "steps_per_measurement": steps,
        "backend": fastest,
        "vs_step_ms_median": best["visual_servoing"]["step_ms_median"],
        "vs_step_ms_p99": best["visual_servoing"]["step_ms_p99"],
        "orientation_step_ms_median": best["orientation"]["step_ms_median"],
        "orientation_step_ms_p99": best["orientation"]["step_ms_p99"],
        "placo_orientation_step_ms_median": placo["step_ms_median"],
        "placo_orientation_step_ms_p99": placo["step_ms_p99"],
        "orientation_ratio_vs_placo": best["orientation"]["step_ms_median"] / placo["step_ms_median"],
        "split_ms_median": {
            mode: {p: best[mode].get(f"{p}_ms_median") for p in PARTS} for mode in ("orientation", "visual_servoing")
        },
        "backends": per_backend,
        "placo": placo,
    }
    _print_table(report)
    return report


def _print_table(r: dict) -> None:
    lines = [f"Control step on {r['robot']}, {r['steps_per_measurement']} closed-loop steps each (ms):",
             f"{'back-end':<18}{'orient. median':>15}{'p99':>8}{'VS median':>11}{'p99':>8}{'VS qp':>8}"]
    for name, b in r["backends"].items():
        o, v = b["orientation"], b["visual_servoing"]
        lines.append(f"{name:<18}{o['step_ms_median']:>15.3f}{o['step_ms_p99']:>8.3f}{v['step_ms_median']:>11.3f}"
                     f"{v['step_ms_p99']:>8.3f}{v.get('qp_ms_median', float('nan')):>8.3f}")
    lines.append(f"{'placo baseline':<18}{r['placo_orientation_step_ms_median']:>15.3f}"
                 f"{r['placo_orientation_step_ms_p99']:>8.3f}")
    lines.append(f"fastest back-end: {r['backend']}; orientation / PlaCo = {r['orientation_ratio_vs_placo']:.2f}")
    for mode, split in r["split_ms_median"].items():
        lines.append(f"  {mode}: " + ", ".join(f"{p} {t:.3f}" for p, t in split.items() if t is not None))
    print("\n".join(lines), file=sys.stderr)
