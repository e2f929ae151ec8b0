"""`orbit-teleop bench`: the control step on one machine, in one run, split by part and by QP back-end.

Every figure is a median or p99 over closed-loop steps of the shipped scenarios (kinematic simulation), so that
the QPs are the ones a real run solves. Comparisons are made in the same process and reported as ratios; the
paper's controller and PlaCo are timed in rounds of whole runs in the order ABBA..., so that a machine that slows
down for a few seconds slows both alike (one run of each, one after the other, the ratio moved by +-10 % between
benchmark runs on this machine).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from app.bench.headless import headless_real_time_factor
from app.bench.machine import machine
from app.config.errors import ConfigError
from app.config.paths import SCENARIOS_DIR as SCENARIOS
from app.config.robot import load_robot_config
from app.config.scenario import load_scenario
from app.control.qp import benchmark_backends
from app.runner.run import ScenarioRunner

RATIO_ROUNDS = 4  # ABBA rounds of whole runs for orientation_ratio_vs_placo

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


def _rounds(runs: dict[str, tuple[Path, list[str]]], steps: int, rounds: int) -> dict[str, dict[str, np.ndarray]]:
    """The per-step arrays of scenario runs repeated `rounds` times each, pooled by run. Each round starts one run
    further along the list and every second one goes backwards (A B C, C B A shifted, ...): no run keeps a place."""
    names = list(runs)
    pooled: dict[str, list[dict]] = {name: [] for name in names}
    for r in range(rounds):
        order = names[r % len(names):] + names[: r % len(names)]
        for name in order if r % 2 == 0 else order[::-1]:
            path, overrides = runs[name]
            pooled[name].append(_step_times(path, steps, overrides)[0])
    return {name: {key: np.concatenate([a[key] for a in arrays]) for key in arrays[0] if key.startswith("step_time")}
            for name, arrays in pooled.items()}


def _part_median(arrays: dict[str, np.ndarray], part: str) -> float | None:
    key = f"step_time_{part}_s"
    return float(np.median(arrays[key]) * 1e3) if key in arrays else None


def _lean_loop(runs: list[tuple[Path, list[str]]], steps: int, block: int = 100) -> list[np.ndarray]:
    """Control step times (s) of orientation scenarios stepped side by side in a loop that does nothing else (no
    metrics between steps), in turns of `block` steps each, the order of the turns alternating."""
    runners = [ScenarioRunner(load_scenario(path, [*overrides, f"duration_s={steps * 0.01}", "dt=0.01"]))
               for path, overrides in runs]
    for runner in runners:
        runner.rig.reset()
    changes = [dict(r.goals) for r in runners]
    times = [np.zeros(steps) for _ in runners]
    for turn, start in enumerate(range(0, steps, block)):
        order = list(range(len(runners)))
        for i in order if turn % 2 == 0 else order[::-1]:
            rig = runners[i].rig
            for k in range(start, min(start + block, steps)):
                if k in changes[i]:
                    rig.set_goal(changes[i][k].value, changes[i][k].waypoints)
                rig.step()
                times[i][k] = rig.controller_seconds
    return times


def run_benchmark(steps: int = 1500, robot: str = "g1", backends: list[str] | None = None, log=None,
                  rounds: int = RATIO_ROUNDS, overrides: list[str] | None = None) -> dict:
    """The shipped G1 yaw 90 and VS pan 25 + tilt 10 scenarios, run on `robot`, per back-end, then PlaCo.

    `overrides` (`--set`) apply to every run first; each measurement then sets its own core, solver and
    controller, which is what it compares."""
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
    on_robot = [*(overrides or []), f'robot="{robot}"']
    per_backend: dict[str, dict] = {}
    for name in backends:  # the Python core, which runs every back-end: a comparison of back-ends alone
        on_backend = [*on_robot, f'solver="{name}"', 'core="python"']
        log(f"bench: {name}: orientation ...")
        o = _measure(orientation, steps, on_backend)
        log(f"bench: {name}: visual servoing ...")
        v = _measure(vs, steps, on_backend)
        per_backend[name] = {"orientation": o, "visual_servoing": v}
        log(f"bench: {name}: orientation {o['step_ms_median']:.3f} ms, VS {v['step_ms_median']:.3f} ms (median)")
    log("bench: PlaCo baseline, orientation ...")
    placo = _measure(orientation, steps, [*on_robot, 'controller="placo"'])
    log(f"bench: placo {placo['step_ms_median']:.3f} ms (median)")

    # Every step median of the report from the same rotating ABBA rounds: compiled and Python cores, orientation
    # and VS, and PlaCo, so that a machine slowing down for a while slows them all alike.
    compiled = [*on_robot, 'solver="daqp"', 'core="compiled"']
    python = [*on_robot, 'solver="daqp"', 'core="python"']
    runs = {"orientation": (orientation, compiled), "vs": (vs, compiled),
            "python_orientation": (orientation, python), "python_vs": (vs, python),
            "placo_orientation": (orientation, [*on_robot, 'controller="placo"']),
            "placo_vs": (vs, [*on_robot, 'controller="placo"'])}
    log(f"bench: {', '.join(runs)}: {rounds} rotating ABBA rounds ...")
    pooled = _rounds(runs, steps, rounds)
    med = {k: float(np.median(a["step_time_s"]) * 1e3) for k, a in pooled.items()}
    p99 = {k: float(np.percentile(a["step_time_s"], 99) * 1e3) for k, a in pooled.items()}
    log("bench: ABBA: " + ", ".join(f"{k} {m:.3f} ms" for k, m in med.items()) + " (median)")
    lean_ours, lean_theirs = (float(np.median(t) * 1e3) for t in _lean_loop(
        [(orientation, compiled), (orientation, [*on_robot, 'controller="placo"'])], steps))
    log(f"bench: lean loop: compiled {lean_ours:.3f} ms, PlaCo {lean_theirs:.3f} ms (median)")
    modes = {"orientation": "orientation", "visual_servoing": "vs"}
    split = {mode: {p: _part_median(pooled[run], p) for p in PARTS} for mode, run in modes.items()}
    report = {
        "machine": machine(),
        "robot": robot,
        "steps_per_measurement": steps,
        "core": "compiled",
        "backend": "daqp",
        "vs_step_ms_median": med["vs"],
        "vs_step_ms_p99": p99["vs"],
        "orientation_step_ms_median": med["orientation"],
        "orientation_step_ms_p99": p99["orientation"],
        "python_orientation_step_ms_median": med["python_orientation"],
        "python_orientation_step_ms_p99": p99["python_orientation"],
        "python_vs_step_ms_median": med["python_vs"],
        "python_vs_step_ms_p99": p99["python_vs"],
        "placo_orientation_step_ms_median": med["placo_orientation"],
        "placo_orientation_step_ms_p99": p99["placo_orientation"],
        "orientation_ratio_vs_placo": med["orientation"] / med["placo_orientation"],
        "vs_step_over_placo_orientation_step": med["vs"] / med["placo_orientation"],
        "placo_vs_step_ms_median": med["placo_vs"],
        "placo_vs_step_ms_p99": p99["placo_vs"],
        "placo_vs_over_placo_orientation_step": med["placo_vs"] / med["placo_orientation"],
        "vs_ratio_vs_placo": med["vs"] / med["placo_vs"],
        "compiled_speedup_orientation": med["python_orientation"] / med["orientation"],
        "compiled_speedup_vs": med["python_vs"] / med["vs"],
        "ratio_rounds": rounds,
        "lean_loop": {"orientation_step_ms_median": lean_ours, "placo_orientation_step_ms_median": lean_theirs,
                      "orientation_ratio_vs_placo": lean_ours / lean_theirs},
        "split_ms_median": split,
        "solver_share": {mode: split[mode]["qp"] / med[run] for mode, run in modes.items()},
        "python_split_ms_median": {mode: {p: _part_median(pooled[f"python_{run}"], p) for p in PARTS}
                                   for mode, run in modes.items()},
        "backends": per_backend,
        "placo": placo,
    }
    # a 20 s g1_yaw_90 through the runner, metrics included
    report["headless_real_time_factor"] = headless_real_time_factor(robot, overrides=list(overrides or []))
    _print_table(report)
    return report


def _print_table(r: dict) -> None:
    lines = [f"Control step on {r['robot']} ({r['machine']['cpu']}, {r['machine']['cores']} cores),"
             f" {r['steps_per_measurement']} closed-loop steps each (ms).",
             "Python core, per QP back-end:",
             f"{'back-end':<18}{'orient. median':>15}{'p99':>8}{'VS median':>11}{'p99':>8}{'VS qp':>8}"]
    for name, b in r["backends"].items():
        o, v = b["orientation"], b["visual_servoing"]
        lines.append(f"{name:<18}{o['step_ms_median']:>15.3f}{o['step_ms_p99']:>8.3f}{v['step_ms_median']:>11.3f}"
                     f"{v['step_ms_p99']:>8.3f}{v.get('qp_ms_median', float('nan')):>8.3f}")
    lines.append(f"{'placo baseline':<18}{r['placo']['step_ms_median']:>15.3f}{r['placo']['step_ms_p99']:>8.3f}")
    lines.append(f"Over {r['ratio_rounds']} rotating ABBA rounds ({r['backend']}): compiled orientation"
                 f" {r['orientation_step_ms_median']:.3f}, VS {r['vs_step_ms_median']:.3f}; Python orientation"
                 f" {r['python_orientation_step_ms_median']:.3f}, VS {r['python_vs_step_ms_median']:.3f};"
                 f" PlaCo orientation {r['placo_orientation_step_ms_median']:.3f},"
                 f" VS {r['placo_vs_step_ms_median']:.3f}")
    lines.append(f"  orientation / PlaCo = {r['orientation_ratio_vs_placo']:.2f} (in a loop that does nothing else:"
                 f" {r['lean_loop']['orientation_ratio_vs_placo']:.2f}), VS / PlaCo orientation ="
                 f" {r['vs_step_over_placo_orientation_step']:.2f}; compiled speed-up: orientation"
                 f" {r['compiled_speedup_orientation']:.1f}x, VS {r['compiled_speedup_vs']:.1f}x")
    for mode, split in r["split_ms_median"].items():
        lines.append(f"  compiled {mode}: " + ", ".join(f"{p} {t:.3f}" for p, t in split.items() if t is not None)
                     + f" (solver share {r['solver_share'][mode]:.0%})")
    print("\n".join(lines), file=sys.stderr)
