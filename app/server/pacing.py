"""Pacing the loop: a fixed-rate schedule on the wall clock, the statistics of the periods actually run, precise
waits, and the scheduling priority the loop asks for.

Step k is due at `t0 + k dt / speed` of the wall clock. A step that starts late is an overrun; when the loop
falls more than `max_lag` periods behind it drops the debt instead of bursting to catch up.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from collections import deque

import numpy as np

from app.server.snapshot import LoopTiming

STATS_EVERY_S = 0.1  # the loop's statistics are computed again at most this often


class Ring:
    """The last `n` values of a per-step figure in an array allocated once: turning a deque of 1000 floats into
    an array for the statistics cost more than a 1 kHz period leaves."""

    def __init__(self, n: int):
        self._a = np.zeros(max(1, n))
        self._i = 0
        self._n = 0

    def append(self, x: float) -> None:
        self._a[self._i] = x
        self._i = (self._i + 1) % len(self._a)
        self._n = min(self._n + 1, len(self._a))

    def values(self) -> np.ndarray:
        return self._a[: self._n] if self._n < len(self._a) else self._a

    def __len__(self) -> int:
        return self._n

    def clear(self) -> None:
        self._i = self._n = 0


def median_p99_ms(ring: Ring) -> tuple[float, float]:
    """Median and 99th percentile (nearest rank), in ms, by one partial sort (np.percentile costs ~5x more)."""
    n = len(ring)
    if not n:
        return 0.0, 0.0
    k50, k99 = (n - 1) // 2, min(n - 1, math.ceil(0.99 * n) - 1)
    part = np.partition(ring.values(), (k50, k99))
    return 1e3 * float(part[k50]), 1e3 * float(part[k99])


class Pacer:
    """Fixed-rate schedule on the wall clock and the statistics of the periods actually run."""

    def __init__(self, dt: float, speed: float, window: int, max_lag: int):
        self.dt, self.speed, self.max_lag = dt, speed, max_lag
        self.periods = Ring(window)
        self.late = Ring(window)  # 1.0 for a step that started more than a period after it was due
        self.due = time.perf_counter()
        self._last_start: float | None = None
        self._sim_wall: deque[tuple[float, float]] = deque(maxlen=window)
        self.busy = Ring(window)  # whole session steps: advance, recording, publishing
        self.controller = Ring(window)  # the controller's step within them
        self._timing: LoopTiming | None = None
        self._timing_until = 0.0

    @property
    def period(self) -> float:
        return self.dt / self.speed

    def set_speed(self, speed: float) -> None:
        self.speed = speed
        self.restart()

    def restart(self) -> None:
        """After a pause: the next step is due now, and no period spans the pause."""
        self._timing = None
        self.due = time.perf_counter()
        self._last_start = None
        self._sim_wall.clear()

    def started_step(self, now: float, sim_t: float) -> None:
        if self._last_start is not None:
            self.periods.append(now - self._last_start)
        self.late.append(float(now - self.due > self.period))
        self._last_start = now
        self._sim_wall.append((now, sim_t))
        self.due += self.period
        if now - self.due > self.max_lag * self.period:
            self.due = now + self.period

    def finished_step(self, started: float) -> None:
        self.busy.append(time.perf_counter() - started)

    def timing(self, rate_hz: float) -> LoopTiming:
        """The statistics, computed again at most every STATS_EVERY_S: over a long window (a benchmark's 14000
        periods) each computation takes half a 1 kHz period, and snapshots go out at 100 Hz."""
        now = time.perf_counter()
        if self._timing is None or now >= self._timing_until or self._timing.rate_hz != rate_hz:
            self._timing = self._compute_timing(rate_hz)
            self._timing_until = now + STATS_EVERY_S
        return dataclasses.replace(self._timing)

    def _compute_timing(self, rate_hz: float) -> LoopTiming:
        (p50, p99), (b50, b99) = median_p99_ms(self.periods), median_p99_ms(self.busy)
        c50, _ = median_p99_ms(self.controller)
        rtf = 0.0
        if len(self._sim_wall) > 1:
            (w0, s0), (w1, s1) = self._sim_wall[0], self._sim_wall[-1]
            rtf = (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0
        return LoopTiming(rate_hz=rate_hz, speed=self.speed,
                          period_ms_median=p50, period_ms_p99=p99, overruns=int(self.late.values().sum()),
                          real_time_factor=rtf, step_ms_median=b50, step_ms_p99=b99, controller_ms_median=c50)

    def reset_stats(self) -> None:
        self._timing = None
        self.periods.clear()
        self.late.clear()
        self.busy.clear()
        self.controller.clear()


FINE_WAIT_S = 2e-3  # the last part of a wait for a step: a precise sleep, the queue polled once before it
SPIN_S = 1e-4  # and its last 0.1 ms spun on the clock (a sleep's wake-up comes a few tens of us late)


def sleep_until(t: float) -> None:
    d = t - time.perf_counter()
    if d > SPIN_S:
        time.sleep(d - SPIN_S)
    while time.perf_counter() < t:
        pass


def raise_priority(niceness: int = -10, fifo_priority: int = 10) -> str:
    """The loop shares the machine with the UI and maybe a software-rendering browser (Chromium raises its own
    GPU process to nice -8): ask the scheduler to run the loop first when it wakes. A real-time FIFO policy where
    permitted (the loop sleeps every period, and the kernel keeps 5 % of each second for everyone else), else a
    higher nice value, else normal priority; the snapshot's `timing.priority` says which.

    Every thread of the process is raised, not only the calling one (Linux schedules threads): a queue's feeder
    thread started before, left at normal priority, was preempted by the browser while it held the GIL, and the
    loop's wake-up waited for it, 1-6 ms (measured in `bench --mpc`: 25-33 overruns of 14000 periods, 9-20 after).
    Threads started later inherit the policy."""
    try:
        _each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(fifo_priority)))
        return f"SCHED_FIFO {fifo_priority}"
    except (OSError, AttributeError):
        pass
    try:
        _each_thread(lambda tid: os.setpriority(os.PRIO_PROCESS, tid, niceness))  # Linux: a thread's id names it
    except OSError:
        return "normal"
    return f"nice {os.getpriority(os.PRIO_PROCESS, 0)}"


def _each_thread(apply) -> None:
    """`apply(tid)` to the calling thread (0), then to this process's other threads (Linux); one that ended
    meanwhile is skipped."""
    apply(0)
    try:
        others = [int(t) for t in os.listdir("/proc/self/task") if int(t) != threading.get_native_id()]
    except OSError:
        return
    for tid in others:
        try:
            apply(tid)
        except ProcessLookupError:
            pass
