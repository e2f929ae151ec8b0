"""`bench --mpc`, live: the MPC planner in its process beside the 1 kHz loop, with a browser watching.

The app runs as `make run` does (loop process, planner process, viser) at 1 kHz with `planner = "mpc"`, one headless
Chromium page on it. The operator's target changes 20 times, mid-turn, every `HOLD_S` seconds of wall clock, to
attitudes drawn once (seed 20, each axis within +-100 deg). Measured: the time from each change's arrival in the
loop to the first step that tracks a plan for it (`switch_ms`, the issue's p95 <= 100 ms), the replans per second,
the solve times and iterations seen live, and the loop's period and overruns over the whole run (p99 <= 1.5 dt,
overruns < 0.1 %). The session is recorded, as an operator's would be: the file's size a minute, plans and all
(the issue's bound: under 15 MB a minute). Last, once the robot has settled, a half turn about its pitch axis: its
time to within 1 deg live (`turn_180_s`, simulated time), against the headless run's.
"""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from app.bench.loop import loop_figures, watching
from app.server import commands as cmd
from app.server.loop import LoopSpec

CHANGES = 20
HOLD_S = 0.6  # wall-clock seconds between two target changes: each change comes mid-turn
RATE_HZ = 1000.0
SEED = 20
POLL_S = 0.01  # the snapshots come at 100 Hz: each look unpickles one, and this process shares the 2 cores
BOUNDS = {"switch_ms_p95": 100.0, "replan_rate_hz": 20.0}


def targets(count: int = CHANGES, seed: int = SEED) -> np.ndarray:
    return np.radians(np.random.default_rng(seed).uniform(-100.0, 100.0, size=(count, 3)))


def run_live_benchmark(overrides=(), browser: bool = True, changes: int = CHANGES, log=None) -> dict:
    from app.ui.app import TeleopApp
    from app.ui.world_view import free_port

    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    window = int((changes * HOLD_S + 2.0) * RATE_HZ)
    with tempfile.TemporaryDirectory(prefix="orbit-bench-") as directory, contextlib.redirect_stdout(sys.stderr):
        path = Path(directory) / "live.mcap"  # recorded as an operator's session is, plans and all
        spec = LoopSpec(overrides=('planner="mpc"', *overrides, f"dt={1.0 / RATE_HZ}"), timing_window=window,
                        record_dir=directory, record_path=str(path))
        app = TeleopApp(spec, port=free_port())
        try:
            with watching(app.url if browser else None):
                out = _measure(app.loop, browser, changes, window, log)
        finally:
            app.close()
        out["recording"] = recording_size(path)
    log(f"bench mpc live: the session's recording takes {out['recording']['mb_per_minute']:.1f} MB a minute at "
        f"{RATE_HZ:.0f} Hz ({out['recording']['plan_answers']} planner answers in it)")
    return out


def recording_size(path: Path) -> dict:
    """The file's size per minute of simulated time, and what the planner's answers take of it (JSON, before the
    file's compression)."""
    from app.record.mcap_file import read_recording

    rec = read_recording(path)
    minutes = (rec.steps[-1].t - rec.steps[0].t) / 60.0 if len(rec.steps) > 1 else float("nan")
    plan_bytes = sum(len(json.dumps(e)) for e in rec.plans)
    return {"mb_per_minute": path.stat().st_size / 1e6 / minutes, "plan_answers": len(rec.plans),
            "plan_answers_mb_per_minute_json": plan_bytes / 1e6 / minutes, "steps": len(rec.steps)}


def _measure(loop, browser: bool, changes: int, window: int, log) -> dict:
    loop.wait_for(lambda s: s.plan is not None and not s.plan.reason, timeout=120)  # the planner is up
    loop.request(cmd.Start())
    switch_ms, solves, iterations, seen = [], [], [], 0
    start = loop.latest().plan.solves
    t0 = time.perf_counter()
    for rpy in targets(changes):
        before = loop.latest().plan.switches
        loop.request(cmd.SetOrientationTarget(tuple(rpy)))
        deadline = time.perf_counter() + HOLD_S
        while True:
            plan = loop.latest().plan
            if plan.solves == seen + 1:  # one new solve since the last look (two in one look are not sampled)
                solves.append(plan.solve_ms)
                iterations.append(plan.iterations)
            seen = plan.solves
            now = time.perf_counter()
            if now >= deadline and plan.switches > before:
                break
            if now > deadline + 10.0:
                raise TimeoutError("no plan tracked for a target change within 10 s")
            time.sleep(POLL_S)
        switch_ms.append(plan.switch_ms)
    wall = time.perf_counter() - t0
    last = loop.latest()
    out = {"changes": changes, "browser": browser, "hold_s": HOLD_S,
           "switch_ms_median": float(np.median(switch_ms)), "switch_ms_p95": float(np.percentile(switch_ms, 95)),
           "switch_ms_max": float(np.max(switch_ms)), "switch_ms": switch_ms,
           "replans": last.plan.solves - start, "replan_rate_hz": (last.plan.solves - start) / wall,
           "solve_ms_median": float(np.median(solves)), "solve_ms_p99": float(np.percentile(solves, 99)),
           "iterations_median": float(np.median(iterations)), "solves_sampled": len(solves),
           "loop": loop_figures(last, window)}
    out["bounds_met"] = {"switch_ms_p95 <= 100": out["switch_ms_p95"] <= BOUNDS["switch_ms_p95"],
                         "replan_rate_hz >= 20": out["replan_rate_hz"] >= BOUNDS["replan_rate_hz"],
                         "loop p99 <= 1.5 dt and overruns < 0.1 %": out["loop"]["meets_target"]}
    out["turn_180_s"] = _half_turn(loop)
    log(f"bench mpc live: {changes} target changes, {'one browser' if browser else 'no browser'}: first plan "
        f"after {out['switch_ms_median']:.0f} ms median, {out['switch_ms_p95']:.0f} ms p95; "
        f"{out['replan_rate_hz']:.1f} replans/s, solve {out['solve_ms_median']:.1f} ms median; loop p99 "
        f"{out['loop']['p99_over_dt']:.2f} dt, {out['loop']['overruns']} overruns; a half turn live: "
        + ("not within 1 deg in 60 s" if out["turn_180_s"] is None else f"{out['turn_180_s']:.2f} s"))
    return out


def _half_turn(loop, timeout_s: float = 60.0) -> float | None:
    """From rest at the last target, the time (simulated) from a target 180 deg about the body's pitch axis to
    within 1 deg of it; None when it is not reached within `timeout_s` (wall clock)."""
    import pinocchio as pin

    try:
        settled = loop.wait_for(lambda s: s.orientation_error < np.radians(1.0), timeout=timeout_s)
        R = pin.rpy.rpyToMatrix(*settled.goal_rpy) @ pin.exp3(np.array([0.0, np.pi, 0.0]))
        loop.request(cmd.SetOrientationTarget(tuple(pin.rpy.matrixToRpy(R))))
        t0 = loop.latest().t  # the reply comes once the loop has taken the target
        done = loop.wait_for(lambda s: s.t > t0 and s.orientation_error < np.radians(1.0), timeout=timeout_s)
    except TimeoutError:
        return None
    return float(done.t - t0)
