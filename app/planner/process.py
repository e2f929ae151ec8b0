"""The planner beside a live loop: its own process, below the loop's priority and above the browser's, so that a
solve of 20-150 ms never runs inside a 1 ms control step.

`PlannerProcess` is a plan source as `InProcessPlans` is (`request`, `take`, `reset`), that never blocks the loop:
a request goes into a queue and its plan comes back later, computed from the state the request carried (a plan is
a function of absolute time, so a late plan is still right about now). At most one request is solved at a time;
the process always takes the newest one waiting. A request for a new goal goes out even while a solve is under
way (`urgent`), and the plans of every request before it are dropped when they come back: they head for the old
goal. The process keeps the plans it sent, with their feedback gains, to warm-start the next request from the one
the loop tracks; what crosses back is the plan without its gains (`Plan.light`), what the tracker needs.

Live, a solve runs in chunks of at most `mpc.live_chunk_iterations` iterations, each continued from the last (with
FDDP's regularization where it ended), and the process looks for a newer request between two: a new goal waits for
at most one chunk of the solve under way. A new goal's plan is sent after its first iteration that moves it (about
8 ms), then after every chunk, and FDDP starts it from the regularization `mpc.live_init_reg`, not its own 1e-9,
which spends the first 8 iterations raising it. A new goal's solve is guarded (`Planner.plan`) until its first plan
that moves is sent: an iterate that would bring a pair under the plan bound is undone, so that the first plan is as
safe as what it started from (unguarded, the first iterates toward a new goal cut through the capsules a third of
the time, and were not tracked). The rest is solved unguarded: guarded, every solve's undone iterates raised the
regularization, the plans crept, and a live half turn took 6.1 s instead of 3.4 s (docs/benchmarks.md); a plan
that cuts through is not tracked, and the one in force is kept.

Failures follow the app's rules: a planner that dies (or cannot start) is reported by `health`, by name and exit
status, and the loop goes on with the strokes; it is never restarted behind the operator's back.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import queue
import time
import traceback
from collections import OrderedDict

import numpy as np

from app.config.controller import PlannerSettings
from app.ipc.channel import LatestValue
from app.planner.closed_loop import PlanRequest, PlanSource
from app.planner.planner import REG_INIT, Plan
from app.record.recorder import (
    STOP,
    blocked_stop_signals,
    describe_exit,
    ignore_stop_signals,
    normal_priority,
    stop_process,
)

RESET = "reset"
PLANNER_NICE = -9  # above the GPU process Chromium raises to -8; below the loop (FIFO, or nice -10 where not allowed)
KEPT_PLANS = 8  # plans the process keeps to warm-start from (the loop tracks one of the last few)


def _serve(robot_name: str, settings: PlannerSettings, d_s: float, requests, status, channel_name: str) -> None:
    """The planner process: build the planner, then solve the newest request, until told to stop or orphaned.
    Plans go into the shared-memory channel `channel_name` (a pipe would block the loop's read of a 20 kB plan
    until this process, preempted mid-write by the loop itself, finished writing it: 2-4 ms measured); whether it
    started goes through `status`."""
    ignore_stop_signals()
    normal_priority()
    _raise_a_little(PLANNER_NICE)
    _name_process("orbit-planner")
    parent = os.getppid()
    try:
        from app.model.capsules import CapsuleSet, non_adjacent_pairs
        from app.model.robot_model import RobotModel
        from app.planner.planner import Planner

        robot = RobotModel.load(robot_name)
        capsules = CapsuleSet(robot.model, robot.config.capsules, non_adjacent_pairs(robot))
        planner = Planner(robot, capsules, settings, d_s=d_s)
        plans = LatestValue(channel_name, create=False)
    except Exception as e:  # a planner that cannot start says why
        status.put(f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
        return
    status.put("")
    kept: OrderedDict[int, Plan] = OrderedDict()
    goal = None
    item = None
    while True:
        if item is None:
            try:
                item = requests.get(timeout=0.5)
            except queue.Empty:
                if os.getppid() != parent:
                    return
                continue
        item = _newest(item, requests, planner, kept)
        if item == STOP:
            return
        if item[0] == RESET:
            item = goal = None
            continue
        _, seq, req, warm_id = item
        item = None
        warm = kept.get(warm_id)
        first = warm is None or goal is None or np.abs(goal - req.goal).max() > 1e-12
        goal = req.goal
        budget = (settings.max_iterations if warm is None else settings.switch_iterations) if first else \
            settings.warm_iterations
        chunk = -(-budget // -(-budget // settings.live_chunk_iterations))  # equal chunks of at most that many
        done, moved = 0, False
        reg = settings.live_init_reg if first else REG_INIT
        while True:  # a new goal: a first plan after one iteration, then on from it on the same state, each sent
            plan = planner.plan(req.q, req.v, req.goal, req.t, warm=warm, anchor=req.anchor,
                                iterations=min(chunk if moved or not first else 1, budget - done), reg=reg,
                                guard=first and not moved, posture=req.posture)
            reg = plan.extras["reg"]
            done += plan.iterations
            moved = moved or plan.iterations > plan.extras["undone"]
            final = done >= budget or plan.status in ("ok", "failed") or plan.iterations == 0
            _keep(kept, seq, plan)
            if (first and moved) or final:
                plans.write((seq, final, plan.light()))
            if final:
                break
            try:  # a newer request (a new goal) is solved instead
                item = requests.get_nowait()
            except queue.Empty:
                warm = plan
                continue
            plans.write((seq, True, None))
            break


def _raise_a_little(niceness: int) -> None:
    """Below the loop (real-time FIFO, or nice -10), above the UI's other processes where permitted: a software-
    rendering browser would otherwise take the planner's core (measured in docs/benchmarks.md)."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, niceness)
    except OSError:
        pass


def _name_process(name: str) -> None:
    """What `top` and `ps -o comm` call it (Linux; elsewhere it keeps the interpreter's name)."""
    try:
        with open("/proc/self/comm", "w") as f:
            f.write(name[:15])
    except OSError:
        pass


def _newest(item, requests, planner, kept):
    """The newest request waiting (or STOP); a reset on the way clears the planner and what it kept."""
    while True:
        if item == STOP:
            return item
        if item[0] == RESET:
            planner.reset()
            kept.clear()
        try:
            item = requests.get_nowait()
        except queue.Empty:
            return item


def _keep(kept: OrderedDict, seq: int, plan: Plan) -> None:
    plan.extras["id"] = seq
    kept[seq] = plan
    kept.move_to_end(seq)
    while len(kept) > KEPT_PLANS:
        kept.popitem(last=False)


class PlannerProcess(PlanSource):
    """Plans from a process beside the loop (see the module). `close` stops it."""

    deterministic = False
    CHECK_S = 0.2  # how often the loop looks whether the process still lives
    CHANNEL_BYTES = 1 << 19  # a light plan of 40 knots pickles to about 20 kB

    def __init__(self, robot_name: str, settings: PlannerSettings, d_s: float):
        self.settings = settings
        ctx = mp.get_context("spawn")
        self._requests = ctx.Queue()
        self._status = ctx.Queue()
        self._channel = LatestValue(size=self.CHANNEL_BYTES)
        self._process = ctx.Process(target=_serve, name="orbit-teleop-planner", daemon=True,
                                    args=(robot_name, settings, d_s, self._requests, self._status,
                                          self._channel.name))
        with blocked_stop_signals():
            self._process.start()
        self._seq = 0
        self._oldest = 1  # plans of requests before this one are dropped (a new goal, a reset)
        self._outstanding = 0  # the newest request sent whose last plan has not come back
        self._seen = 0  # the channel's sequence last read
        self._ready = False
        self._error = ""
        self._next_check = 0.0
        self._newest: Plan | None = None

    # --- the plan source ---------------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self._outstanding > 0 and not self._error

    @property
    def gone(self) -> bool:
        return bool(self._error)

    def replan_steps(self, dt: float, settings) -> int:
        return max(1, round(settings.live_replan_s / dt))

    def reset(self) -> None:
        self._oldest = self._seq + 1
        self._outstanding = 0
        self._newest = None
        if not self._error:
            self._requests.put((RESET,))

    def request(self, req: PlanRequest, urgent: bool = False) -> None:
        if self._error:
            return
        self._seq += 1
        if urgent:
            self._oldest = self._seq
        warm = req.warm.extras.get("id") if req.warm is not None else None
        self._requests.put(("request", self._seq, dataclasses.replace(req, warm=None), warm))
        self._outstanding = self._seq

    def take(self) -> Plan | None:
        """The newest plan back since the last take, for a request not superseded; None otherwise."""
        self._look()
        plan, self._newest = self._newest, None
        return plan

    def health(self) -> str:
        """"" while the planner works; why not otherwise (starting, or gone and why)."""
        self._look()
        if self._error:
            return self._error
        return "" if self._ready else "planner starting"

    def _look(self) -> None:
        """The newest plan in the channel (kept for `take`), and, a few times a second, whether the process
        started, failed or died."""
        got = self._channel.read_new(self._seen)
        if got is not None:
            self._seen, (seq, final, plan) = got
            if final and seq >= self._outstanding:
                self._outstanding = 0
            if seq >= self._oldest and plan is not None:
                self._newest = plan
        now = time.monotonic()
        if self._error or now < self._next_check:
            return
        self._next_check = now + self.CHECK_S
        try:
            failure = self._status.get_nowait()
            if failure:
                self._fail(f"the planner could not start: {failure}")
            else:
                self._ready = True
        except queue.Empty:
            pass
        if not self._error and not self._process.is_alive():
            self._fail(describe_exit("the planner process", self._process.exitcode))

    def _fail(self, reason: str) -> None:
        self._error = reason.splitlines()[0] if reason else "the planner process is gone"
        self._outstanding = 0

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def close(self, timeout: float = 2.0) -> None:
        stop_process(self._process, self._requests, timeout, (self._requests, self._status))
        self._channel.close()

