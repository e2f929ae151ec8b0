"""`orbit-teleop bench`: the control step on one machine, in one run, split by part and by QP back-end.

Every figure is a median or p99 over closed-loop steps of the shipped scenarios (kinematic simulation), so that
the QPs are the ones a real run solves. Comparisons are made in the same process and reported as ratios; the
paper's controller and PlaCo are timed in rounds of whole runs in the order ABBA..., so that a machine that slows
down for a few seconds slows both alike (one run of each, one after the other, the ratio moved by +-10 % between
benchmark runs on this machine).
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


def _step_times(path: Path, steps: int, overrides: list[str]) -> tuple[dict, dict]:
    scenario = load_scenario(path, [*overrides, f"duration_s={steps * 0.01}", "dt=0.01"])
    result = ScenarioRunner(scenario).run()
    return result.arrays, result.summary


def _measure(path: Path, steps: int, overrides: list[str]) -> dict:
    a, s = _step_times(path, steps, overrides)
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


def _abba(runs: list[tuple[Path, list[str]]], steps: int, rounds: int) -> list[np.ndarray]:
    """Step times (s) of two scenario runs repeated `rounds` times each in the order A B B A A B ..., pooled."""
    pooled: list[list[np.ndarray]] = [[], []]
    for r in range(rounds):
        for i in (0, 1) if r % 2 == 0 else (1, 0):
            path, overrides = runs[i]
            pooled[i].append(_step_times(path, steps, overrides)[0]["step_time_s"])
    return [np.concatenate(p) for p in pooled]


def _lean_loop(runs: list[tuple[Path, list[str]]], steps: int, block: int = 100) -> list[np.ndarray]:
    """Control step times (s) of orientation scenarios stepped side by side in a loop that does nothing else (no
    metrics between steps), in turns of `block` steps each, the order of the turns alternating."""
    runners = []
    for path, overrides in runs:
        runner = ScenarioRunner(load_scenario(path, [*overrides, f"duration_s={steps * 0.01}", "dt=0.01"]))
        runner.sim.reset(runner.q0.copy())
        runner.controller.reset(runner.q0.copy(), None)
        runners.append(runner)
    q = [r.q0.copy() for r in runners]
    changes = [dict(r.targets) for r in runners]
    times = [np.zeros(steps) for _ in runners]
    for turn, start in enumerate(range(0, steps, block)):
        order = list(range(len(runners)))
        for i in order if turn % 2 == 0 else order[::-1]:
            runner = runners[i]
            for k in range(start, min(start + block, steps)):
                if k in changes[i]:
                    runner.apply_target(changes[i][k])
                t0 = time.perf_counter()
                res = runner.controller.step(q[i])
                times[i][k] = time.perf_counter() - t0
                q[i], _ = runner.sim.step(q[i], res.v, runner.scenario.dt)
    return times


def run_benchmark(steps: int = 1500, robot: str = "g1", backends: list[str] | None = None, log=None,
                  rounds: int = 4) -> dict:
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
    placo = _measure(orientation, steps, [on_robot, 'controller="placo"'])
    log(f"bench: placo {placo['step_ms_median']:.3f} ms (median)")

    clean = {n: r for n, r in per_backend.items()
             if r["visual_servoing"]["qp_failures"] == 0 and r["orientation"]["qp_failures"] == 0}
    fastest = min(clean or per_backend, key=lambda n: per_backend[n]["visual_servoing"]["step_ms_median"])
    best = per_backend[fastest]
    log(f"bench: {fastest} against PlaCo, orientation, {rounds} runs each in ABBA order ...")
    ours, theirs = (np.median(t) * 1e3 for t in _abba(
        [(orientation, [on_robot, f'solver="{fastest}"']), (orientation, [on_robot, 'controller="placo"'])], steps,
        rounds))
    log(f"bench: ABBA: {fastest} {ours:.3f} ms, PlaCo {theirs:.3f} ms (median)")
    lean_ours, lean_theirs = (float(np.median(t) * 1e3) for t in _lean_loop(
        [(orientation, [on_robot, f'solver="{fastest}"']), (orientation, [on_robot, 'controller="placo"'])], steps))
    log(f"bench: lean loop: {fastest} {lean_ours:.3f} ms, PlaCo {lean_theirs:.3f} ms (median)")
    report = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "robot": robot,
        "steps_per_measurement": steps,
        "backend": fastest,
        "vs_step_ms_median": best["visual_servoing"]["step_ms_median"],
        "vs_step_ms_p99": best["visual_servoing"]["step_ms_p99"],
        "orientation_step_ms_median": float(ours),
        "orientation_step_ms_p99": best["orientation"]["step_ms_p99"],
        "placo_orientation_step_ms_median": float(theirs),
        "placo_orientation_step_ms_p99": placo["step_ms_p99"],
        "orientation_ratio_vs_placo": float(ours / theirs),
        "orientation_ratio_vs_placo_single_runs": best["orientation"]["step_ms_median"] / placo["step_ms_median"],
        "ratio_rounds": rounds,
        "lean_loop": {"orientation_step_ms_median": lean_ours, "placo_orientation_step_ms_median": lean_theirs,
                      "orientation_ratio_vs_placo": lean_ours / lean_theirs},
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
    lines.append(f"fastest back-end: {r['backend']}; over {r['ratio_rounds']} ABBA runs each: orientation"
                 f" {r['orientation_step_ms_median']:.3f} ms, PlaCo {r['placo_orientation_step_ms_median']:.3f} ms,"
                 f" orientation / PlaCo = {r['orientation_ratio_vs_placo']:.2f}"
                 f" (single runs above: {r['orientation_ratio_vs_placo_single_runs']:.2f}; in a loop that does"
                 f" nothing else: {r['lean_loop']['orientation_ratio_vs_placo']:.2f})")
    for mode, split in r["split_ms_median"].items():
        lines.append(f"  {mode}: " + ", ".join(f"{p} {t:.3f}" for p, t in split.items() if t is not None))
    print("\n".join(lines), file=sys.stderr)
