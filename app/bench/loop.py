"""`orbit-teleop bench --loop`: the server loop's period under the whole app, on this machine, in one run.

For each rate (`--rates`, Hz: 100, 500 and 1000 by default) the full app runs (loop process + viser publisher),
the robot turns toward a 45 deg yaw target, and the loop reports its own statistics over the measurement window:
its period, its overruns, its real-time factor, and the whole session step (advance, recording, publishing), first
with no browser, then with one headless Debian Chromium rendering the page. The per-step parameters are rescaled
with `dt` (app/config/per_step.py). The aim at every rate, on 2 cores with the page watching: `p99_over_dt <= 1.5`,
overruns below 0.1 % of the steps, a real-time factor >= 0.995.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time

import numpy as np

from app.bench.machine import machine
from app.server import commands as cmd
from app.server.loop import LoopSpec

RATES_HZ = (100.0, 500.0, 1000.0)
TARGET = {"p99_over_dt": 1.5, "overrun_fraction": 1e-3, "real_time_factor": 0.995}
LEAN_STEP = 2.0  # the session step's median over the controller step's


def meets_target(run: dict) -> bool:
    return (run["p99_over_dt"] <= TARGET["p99_over_dt"] and run["overrun_fraction"] < TARGET["overrun_fraction"]
            and run["real_time_factor"] >= TARGET["real_time_factor"])


def _measure(rate_hz: float, browser: bool, seconds: float, robot: str, log, overrides=()) -> dict:
    from app.ui.app import TeleopApp
    from app.ui.world_view import free_port

    dt = 1.0 / rate_hz
    window = int(seconds * rate_hz)
    app = TeleopApp(LoopSpec(robot=robot, overrides=(*overrides, f"dt={dt}"), timing_window=window), port=free_port())
    try:
        with watching(app.url if browser else None):
            return _measured(app, rate_hz, browser, seconds, window, log)
    finally:
        app.close()


@contextlib.contextmanager
def watching(url: str | None):
    """One headless Chromium page on the app at `url` while the block runs (None: no browser)."""
    if url is None:
        yield
        return
    from playwright.sync_api import sync_playwright

    from app.tools.browser import launch

    pw = sync_playwright().start()
    chromium = None
    try:
        chromium = launch(pw)
        page = chromium.new_page(viewport={"width": 1200, "height": 780})
        page.goto(url)
        page.get_by_role("button", name="Take control").wait_for(timeout=60_000)
        yield
    finally:
        if chromium is not None:
            chromium.close()
        pw.stop()


def _measured(app, rate_hz: float, browser: bool, seconds: float, window: int, log) -> dict:
    loop = app.loop
    loop.request(cmd.SetOrientationTarget((0.0, 0.0, np.radians(45.0))))
    loop.request(cmd.Start())
    time.sleep(1.0 + seconds)  # the statistics window holds the last `seconds`: the warm-up second drops out
    out = {"rate_hz": rate_hz, "browser": browser, **loop_figures(loop.latest(), window)}
    t = loop.latest().timing
    log(f"bench loop: {rate_hz:.0f} Hz, {'one browser' if browser else 'no browser'}: period median "
        f"{t.period_ms_median:.3f} ms, p99 {t.period_ms_p99:.3f} ms ({out['p99_over_dt']:.2f} dt), "
        f"{t.overruns} overruns ({100 * out['overrun_fraction']:.2f} %), real time x{t.real_time_factor:.3f}, "
        f"session step median {t.step_ms_median:.3f} ms p99 {t.step_ms_p99:.3f} ms "
        f"({out['session_over_controller_step']:.2f} x the controller's {t.controller_ms_median:.3f}), "
        f"{t.priority}")
    return out


def loop_figures(s, window: int) -> dict:
    """The loop's own statistics over its last `window` periods (a snapshot's timing), against the targets."""
    t, dt = s.timing, s.dt
    out = {"dt_ms": 1e3 * dt, "period_ms_median": t.period_ms_median, "period_ms_p99": t.period_ms_p99,
           "p99_over_dt": t.period_ms_p99 / (1e3 * dt), "overruns": t.overruns,
           "overrun_fraction": t.overruns / window, "window_steps": window,
           "steps": s.steps, "real_time_factor": t.real_time_factor,
           "session_step_ms_median": t.step_ms_median, "session_step_ms_p99": t.step_ms_p99,
           "controller_step_ms_median": t.controller_ms_median,
           "session_over_controller_step": t.step_ms_median / max(t.controller_ms_median, 1e-9),
           "controller_step_ms_last": s.step_ms, "loop_priority": t.priority}
    out["meets_target"] = meets_target(out)
    out["lean_step"] = out["session_over_controller_step"] <= LEAN_STEP  # the rig adds at most one controller step
    return out


def recording_cost(steps: int = 1500, robot: str = "g1") -> dict:
    """What recording adds to each loop step (building the step's record, and per batch pickling and queueing it
    for the recorder process, as `_LoopRecorder` does), on average, against the step's median, in this process
    on the same session. The queue's feeder thread is started before the timing (once per process, 15 ms)."""
    import multiprocessing as mp

    from app.record.feed import RecorderFeed
    from app.server.session import TeleopSession, default_scenario

    session = TeleopSession(default_scenario(robot))
    session.apply(cmd.SetOrientationTarget((0.0, 0.0, np.radians(45.0))))
    session.apply(cmd.Start())
    q = mp.get_context("spawn").Queue()
    feed = RecorderFeed(q)
    q.put(("started",))
    step_s, record_s = np.zeros(steps), np.zeros(steps)
    for k in range(steps):
        t0 = time.perf_counter()
        session.advance()
        t1 = time.perf_counter()
        feed.step(session.packed_step_record())
        record_s[k], step_s[k] = time.perf_counter() - t1, t1 - t0
    q.close()
    q.cancel_join_thread()
    return {"step_ms_median": 1e3 * float(np.median(step_s)), "record_ms_mean": 1e3 * float(np.mean(record_s)),
            "record_over_step": float(np.mean(record_s) / np.median(step_s))}


def _rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


MEMORY_RUN_FACTOR = 6.0  # the memory run lasts this many times a measured run (the default 10 s: a minute)


def memory_without_recorder(seconds: float = 60.0, robot: str = "g1", rate_hz: float = 1000.0) -> dict:
    """The loop's resident memory over `seconds` of a recorded session whose recorder was killed at the start: a
    loop that went on queuing records for a dead recorder grew by about 6 MB a minute."""
    import signal
    import tempfile
    from pathlib import Path

    from app.server.loop import LoopProcess

    with tempfile.TemporaryDirectory(prefix="orbit-bench-") as directory, \
            LoopProcess(LoopSpec(robot=robot, overrides=(f"dt={1.0 / rate_hz}",), record_dir=directory,
                                 record_path=str(Path(directory) / "gone.mcap"))) as loop:
        loop.request(cmd.SetOrientationTarget((0.0, 0.0, np.radians(45.0))))
        loop.request(cmd.Start())
        children = [int(p.name) for p in Path("/proc").glob("[0-9]*")
                    if _parent(p) == loop.pid]
        for pid in children:
            os.kill(pid, signal.SIGKILL)
        snap = loop.wait_for(lambda s: s.recording_error, timeout=30)
        queued, rss0, t0 = snap.recording_queued, _rss_mb(loop.pid), time.monotonic()
        deadline = t0 + seconds
        while time.monotonic() < deadline:
            time.sleep(0.5)
        rss1, last = _rss_mb(loop.pid), loop.latest()
        minutes = (time.monotonic() - t0) / 60.0
    return {"seconds": seconds, "rate_hz": rate_hz, "rss_mb_start": rss0, "rss_mb_end": rss1,
            "growth_mb_per_minute": (rss1 - rss0) / minutes, "queued_after_failure": last.recording_queued - queued,
            "recording_error": snap.recording_error}


def _parent(proc) -> int:
    try:
        return int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return -1


def run_loop_benchmark(seconds: float = 10.0, robot: str = "g1", rates=RATES_HZ, browser: bool = True,
                       log=None, overrides: tuple[str, ...] = ()) -> dict:
    """`overrides` (`--set`) apply to the interactive session of every run, before its rate."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    runs = []
    for rate in rates:
        for with_browser in ((False, True) if browser else (False,)):
            with contextlib.redirect_stdout(sys.stderr):  # viser's messages: stdout carries only the --json report
                runs.append(_measure(rate, with_browser, seconds, robot, log, tuple(overrides)))
    rec = recording_cost(robot=robot)
    log(f"bench loop: recording costs {rec['record_ms_mean']:.3f} ms per step, {100 * rec['record_over_step']:.1f} % "
        f"of the step ({rec['step_ms_median']:.3f} ms)")
    memory = memory_without_recorder(seconds=MEMORY_RUN_FACTOR * seconds, robot=robot)
    log(f"bench loop: without its recorder the loop grew {memory['growth_mb_per_minute']:.2f} MB a minute "
        f"({memory['queued_after_failure']} items queued after the failure)")
    return {"machine": machine(), "loop": runs, "seconds_per_run": seconds,
            "recording": rec, "loop_memory_without_recorder": memory}
