"""The server loop: a `TeleopSession` stepped at a fixed rate on simulation time, in its own process.

A UI in the same process as the controller stalls it (a 30 Hz viser publisher pushed a 500 Hz loop's period
p99 to 13.8 ms; in its own process 2.0 ms, see ../shared/NOTES.md). So the session lives in a child process:
commands go in through a queue and are applied between two steps; the newest snapshot comes out through a
shared-memory latest-value channel that never blocks the loop. `LoopProcess` is the one client interface, used
alike by the viser app, the tests and scripts (headless: nothing here imports a UI).

Step k is due at `t0 + k dt / speed` of the wall clock. A step that starts late is an overrun; when the loop
falls more than `max_lag_periods` behind it drops the debt instead of bursting to catch up.

At 1 kHz a period has no room for a snapshot per step (building, pickling and the timing statistics cost about as
much as the compiled step itself): snapshots go out at `publish_hz` at most, those with the capsule view and the
active constraints (`detail`, the costly part) at `detail_hz` at most, in the idle part of the periods
(`_Publisher`); a detailed one at once after every command and whenever the session stops stepping.
"""

from __future__ import annotations

import gc
import math
import multiprocessing as mp
import os
import pickle
import queue
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.config.errors import ConfigError
from app.config.fields import check_float
from app.server import commands as cmd
from app.server.channel import LatestValue
from app.server.snapshot import LoopTiming, Snapshot

STARTUP_ID = 0  # the reply id of the loop's start (or its failure to start)


@dataclass(frozen=True)
class LoopSpec:
    """What the loop process builds: the robot, a scenario file (or the default interactive one), its
    overrides, and the pace."""

    robot: str = "g1"
    scenario: str | None = None
    overrides: tuple[str, ...] = ()
    speed: float = 1.0
    publish_hz: float = 100.0  # snapshots at most this often (also after every command and on pausing)
    detail_hz: float = 30.0  # snapshots with the capsule view and active constraints at most this often (the UI's)
    timing_window: int = 1000  # periods kept for the statistics
    max_lag_periods: int = 5
    raise_priority: bool = True
    record_dir: str | None = None  # where StartRecording writes; None: recording off
    record_path: str | None = None  # record from the start into this file (its directory is the record dir)

    def build_session(self):
        from app.config.scenario import load_scenario
        from app.server.session import TeleopSession, default_scenario

        if self.scenario is not None:
            scenario = load_scenario(self.scenario, list(self.overrides))
            if scenario.robot != self.robot:
                raise ConfigError("--robot", f"{self.scenario} is a scenario for {scenario.robot!r}, not "
                                             f"{self.robot!r}")
            return TeleopSession(scenario, use_scenario_target=True)
        return TeleopSession(default_scenario(self.robot, list(self.overrides)))


def check_speed(value) -> float:
    return check_float("speed", value, positive=True, minimum=0.01, maximum=100.0)


class _Ring:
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


def _median_p99_ms(ring: _Ring) -> tuple[float, float]:
    """Median and 99th percentile (nearest rank), in ms, by one partial sort (np.percentile costs ~5x more)."""
    n = len(ring)
    if not n:
        return 0.0, 0.0
    k50, k99 = (n - 1) // 2, min(n - 1, math.ceil(0.99 * n) - 1)
    part = np.partition(ring.values(), (k50, k99))
    return 1e3 * float(part[k50]), 1e3 * float(part[k99])


class _Pacer:
    """Fixed-rate schedule on the wall clock and the statistics of the periods actually run."""

    def __init__(self, dt: float, speed: float, window: int, max_lag: int):
        self.dt, self.speed, self.max_lag = dt, speed, max_lag
        self.periods = _Ring(window)
        self.late = _Ring(window)  # 1.0 for a step that started more than a period after it was due
        self.due = time.perf_counter()
        self._last_start: float | None = None
        self._sim_wall: deque[tuple[float, float]] = deque(maxlen=window)
        self.busy = _Ring(window)  # whole session steps: advance, recording, publishing

    @property
    def period(self) -> float:
        return self.dt / self.speed

    def set_speed(self, speed: float) -> None:
        self.speed = speed
        self.restart()

    def restart(self) -> None:
        """After a pause: the next step is due now, and no period spans the pause."""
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
        (p50, p99), (b50, b99) = _median_p99_ms(self.periods), _median_p99_ms(self.busy)
        rtf = 0.0
        if len(self._sim_wall) > 1:
            (w0, s0), (w1, s1) = self._sim_wall[0], self._sim_wall[-1]
            rtf = (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0
        return LoopTiming(rate_hz=rate_hz, speed=self.speed,
                          period_ms_median=p50, period_ms_p99=p99, overruns=int(self.late.values().sum()),
                          real_time_factor=rtf, step_ms_median=b50, step_ms_p99=b99)

    def reset_stats(self) -> None:
        self.periods.clear()
        self.late.clear()
        self.busy.clear()


FINE_WAIT_S = 2e-3  # the last part of a wait for a step: a precise sleep, the queue polled once before it
SPIN_S = 1e-4  # and its last 0.1 ms spun on the clock (a sleep's wake-up comes a few tens of us late)


def _sleep_until(t: float) -> None:
    d = t - time.perf_counter()
    if d > SPIN_S:
        time.sleep(d - SPIN_S)
    while time.perf_counter() < t:
        pass


def _raise_priority(niceness: int = -10, fifo_priority: int = 10) -> str:
    """The loop shares the machine with the UI and maybe a software-rendering browser (Chromium raises its own
    GPU process to nice -8): ask the scheduler to run the loop first when it wakes. A real-time FIFO policy where
    permitted (the loop sleeps every period, and the kernel keeps 5 % of each second for everyone else), else a
    higher nice value, else normal priority; the snapshot's `timing.priority` says which."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
        return f"SCHED_FIFO {fifo_priority}"
    except (OSError, AttributeError):
        pass
    try:
        os.nice(niceness)
    except OSError:
        return "normal"
    return f"nice {os.nice(0)}"


class _Publisher:
    """Snapshots into the channel without overrunning the loop's periods.

    The work comes in units that each fit the idle part of a period: a light snapshot (built and written), or a
    detailed one (the capsule view, the active constraints) in two periods, built in one and written in the next.
    A unit goes when due and when what is left of the period exceeds what it has been costing (a decaying maximum),
    or when overdue by 4 of its periods.
    """

    def __init__(self, session, pacer: _Pacer, channel: LatestValue, priority: str, publish_hz: float,
                 detail_hz: float):
        self.session, self.pacer, self.channel, self.priority = session, pacer, channel, priority
        self.min_publish, self.min_detail = 1.0 / publish_hz, 1.0 / min(detail_hz, publish_hz)
        self.cost = {"light": 0.0, "build": 0.0, "write": 0.0}  # s
        self.pending: Snapshot | None = None  # built, to be written
        self.seq = self.last_id = 0
        self.last = self.last_detail = 0.0  # when the last snapshot was written, the last detailed one built

    def _write(self, snap: Snapshot) -> None:
        self.seq += 1
        snap.timing = self.pacer.timing(1.0 / self.session.settings.dt)
        snap.timing.priority = self.priority
        snap.seq, snap.wall_time, snap.last_command_id = self.seq, time.time(), self.last_id
        self.channel.write(snap)
        self.last = time.perf_counter()

    def _timed(self, unit: str, work) -> None:
        t0 = time.perf_counter()
        work()
        self.cost[unit] = max(time.perf_counter() - t0, 0.95 * self.cost[unit])

    def now(self) -> None:
        """A detailed snapshot at once (at the start, after commands, when the stepping stops)."""
        self.pending = None
        self._write(self.session.snapshot(detail=True))
        self.last_detail = self.last

    def after_step(self, now: float) -> None:
        if not self.session.wants_step():
            self.now()
            return
        left = self.pacer.due - now

        def fits(unit: str, since: float, every: float) -> bool:
            return left > self.cost[unit] or since > 4 * every

        if self.pending is not None:
            if fits("write", now - self.last_detail, self.min_detail):
                snap, self.pending = self.pending, None
                self._timed("write", lambda: self._write(snap))
        elif now - self.last_detail >= self.min_detail and fits("build", now - self.last_detail, self.min_detail):
            self.last_detail = now
            self._timed("build", self._build)
        elif now - self.last >= self.min_publish and fits("light", now - self.last, self.min_publish):
            self._timed("light", lambda: self._write(self.session.snapshot(detail=False)))

    def _build(self) -> None:
        self.pending = self.session.snapshot(detail=True)


def _loop_main(spec: LoopSpec, commands, replies, channel_name: str, stop, record_queue=None) -> None:
    """The child process: build the session, then step, apply commands and publish until told to stop."""
    channel = LatestValue(channel_name, create=False)
    priority = _raise_priority() if spec.raise_priority else "normal"
    try:
        session = spec.build_session()
    except ConfigError as e:
        replies.put(cmd.Reply(STARTUP_ID, False, str(e)))
        channel.close()
        return
    except Exception as e:  # a failed start is reported, never silent
        replies.put(cmd.Reply(STARTUP_ID, False, f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
        channel.close()
        return
    pacer = _Pacer(session.settings.dt, spec.speed, spec.timing_window, spec.max_lag_periods)
    recorder = _LoopRecorder(record_queue, spec, session) if record_queue is not None else None
    if recorder is not None and spec.record_path:
        session.recording = recorder.start(spec.record_path)
    publisher = _Publisher(session, pacer, channel, priority, spec.publish_hz, spec.detail_hz)
    gc.freeze()  # the session's objects leave the collector's generations: no long collection pauses the loop
    publisher.now()
    replies.put(cmd.Reply(STARTUP_ID, True, f"{session.robot.config.name} ready"))
    was_stepping = False
    parent = os.getppid()
    try:
        while not stop.is_set():
            if os.getppid() != parent:  # the app died without stopping us (SIGKILL): never run unattended
                break
            wants = session.wants_step()
            remaining = pacer.due - time.perf_counter() if wants else 0.05
            try:  # a queue's timed wait rounds up to whole milliseconds (poll(2)): it ends a millisecond early
                env = commands.get(timeout=remaining - FINE_WAIT_S / 2 if wants else remaining) \
                    if remaining > FINE_WAIT_S or not wants else commands.get_nowait()
            except queue.Empty:
                env = None
            answers = []
            while env is not None:
                publisher.last_id = env.id
                steps_before = session.steps
                answers.append(_apply(session, pacer, env, recorder))
                if recorder is not None:
                    recorder.command(_command_record(session, env, answers[-1], steps_before))
                try:
                    env = commands.get_nowait()
                except queue.Empty:
                    env = None
            if answers:  # published before answering: a reply means the snapshot already shows its effect
                publisher.now()
                for answer in answers:
                    replies.put(answer)
            if not session.wants_step():
                was_stepping = False
                continue
            now = time.perf_counter()
            if now < pacer.due:
                if pacer.due - now > FINE_WAIT_S:
                    continue
                _sleep_until(pacer.due)
                now = time.perf_counter()
            if not was_stepping:
                pacer.restart()
                now = pacer.due
            was_stepping = True
            pacer.started_step(now, session.t)
            try:
                if session.advance() and recorder is not None and recorder.path:
                    recorder.step(session)
            except Exception as e:  # the loop survives a failed step; the robot is stopped
                session.run_state = "paused"
                session.message = f"step failed, paused: {type(e).__name__}: {e}"
                was_stepping = False
            publisher.after_step(time.perf_counter())
            pacer.finished_step(now)
    finally:
        if recorder is not None and recorder.path:
            recorder.stop()
        channel.close()


class _LoopRecorder:
    """The loop's side of recording: the accepted commands since the loop started (the prelude a replay needs
    to rebuild the state a recording begins in) and the feed to the recorder process."""

    BATCH = 10  # steps per queue put: one put per step cost the loop more than building the records

    def __init__(self, queue, spec: LoopSpec, session):
        self.queue, self.spec, self.session = queue, spec, session
        self.initial_scenario = session.scenario.data
        self.log: list[dict] = []
        self.path = ""
        self._batch: list[tuple] = []

    def step(self, session) -> None:
        self._batch.append(session.packed_step_record())
        if len(self._batch) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        """One put per batch, pickled here: the queue's feeder thread then only writes bytes, instead of
        pickling the batch while holding the GIL that the loop's next step waits for."""
        if self._batch:
            self.queue.put(("steps", pickle.dumps(self._batch, protocol=pickle.HIGHEST_PROTOCOL)))
            self._batch = []

    def command(self, rec) -> None:
        if rec.ok and rec.name not in ("StartRecording", "StopRecording"):
            self.log.append(rec.to_json())
        if self.path:
            self.flush()  # steps and commands reach the file in the order they happened
            self.queue.put(rec)

    def start(self, path: str) -> str:
        from app.record.metadata import session_metadata

        s = self.session
        meta = session_metadata("session", s.robot.config, self.initial_scenario, s.settings,
                                use_scenario_target=self.spec.scenario is not None, speed=self.spec.speed,
                                prelude=list(self.log), start_step=s.steps)
        if self.path:
            self.stop()
        self._batch = []
        self.queue.put(("open", path, meta))
        self.path = path
        return path

    def stop(self) -> str:
        path, self.path = self.path, ""
        if path:
            self.flush()
            self.queue.put(("close",))
        return path


def _command_record(session, env: cmd.Envelope, reply: cmd.Reply, steps_before: int):
    from app.record.records import CommandRecord, command_fields

    fields = command_fields(env.command)
    if isinstance(env.command, cmd.LoadScenario) and reply.ok:
        fields["scenario_data"] = session.scenario.data  # the file may change: keep what was loaded
    return CommandRecord(step=steps_before, t=session.t, wall_time=time.time(), sender=env.sender,
                         name=type(env.command).__name__, fields=fields, ok=reply.ok, message=reply.message)


def _apply(session, pacer: _Pacer, env: cmd.Envelope, recorder: _LoopRecorder | None = None) -> cmd.Reply:
    c = env.command
    try:
        if isinstance(c, (cmd.StartRecording, cmd.StopRecording)):
            session.check_sender(env.sender, type(c).__name__)
            if recorder is None:
                raise ConfigError(type(c).__name__, "recording is off (start the app with a record directory)")
            if isinstance(c, cmd.StopRecording):
                path = recorder.stop()
                message = f"recording stopped: {path}" if path else "not recording"
            else:
                from app.record.recorder import recording_name

                path = str(Path(recorder.spec.record_dir or Path(recorder.spec.record_path).parent)
                           / recording_name(c.name))
                message = f"recording to {recorder.start(path)}"
            session.recording = recorder.path
        elif isinstance(c, cmd.SetSpeed):
            session.check_sender(env.sender, "SetSpeed")
            pacer.set_speed(check_speed(c.factor))
            message = f"speed x{pacer.speed:g}"
        else:
            message = session.apply(c, env.sender)
            if isinstance(c, (cmd.Reset, cmd.LoadScenario)):
                pacer.dt = session.settings.dt  # a scenario may bring its own control period
                pacer.restart()
                pacer.reset_stats()
    except ConfigError as e:
        return cmd.Reply(env.id, False, str(e), env.sender)
    except Exception as e:  # a command that breaks is refused, the loop goes on
        return cmd.Reply(env.id, False, f"{type(c).__name__} failed: {type(e).__name__}: {e}", env.sender)
    return cmd.Reply(env.id, True, message, env.sender)


class LoopProcess:
    """Starts the loop process and talks to it: `send` commands, read the `latest` snapshot, collect replies.

    Thread-safe: a UI's callbacks may send from several threads while another drains the replies.
    """

    def __init__(self, spec: LoopSpec | None = None):
        self.spec = spec or LoopSpec()
        check_speed(self.spec.speed)
        ctx = mp.get_context("spawn")
        self._commands = ctx.Queue()
        self._replies = ctx.Queue()
        self._stop = ctx.Event()
        self._channel = LatestValue()
        self._recorder = None
        if self.spec.record_path or self.spec.record_dir:
            from app.record.recorder import RecorderProcess

            self._recorder = RecorderProcess(ctx)
        self._process = ctx.Process(target=_loop_main, name="orbit-teleop-loop",
                                    args=(self.spec, self._commands, self._replies, self._channel.name, self._stop,
                                          self._recorder.queue if self._recorder else None),
                                    daemon=True)
        self._lock = threading.Lock()
        self._next_id = STARTUP_ID
        self._received: dict[int, cmd.Reply] = {}
        self._unclaimed: deque[cmd.Reply] = deque(maxlen=1000)
        self._waited: set[int] = set()

    def start(self, timeout: float = 120.0) -> LoopProcess:
        """Starts the process and waits until its session is built; a bad robot or scenario raises ConfigError."""
        self._process.start()
        self._waited.add(STARTUP_ID)
        reply = self._wait_reply(STARTUP_ID, timeout)
        if not reply.ok:
            self.close()
            key, _, reason = reply.message.partition(": ")
            raise ConfigError(key, reason) if reason else ConfigError("", reply.message)
        return self

    def __enter__(self) -> LoopProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    def send(self, command, sender: str = "") -> int:
        with self._lock:
            self._next_id += 1
            cid = self._next_id
        self._commands.put(cmd.Envelope(cid, command, sender))
        return cid

    def request(self, command, timeout: float = 10.0, sender: str = "") -> cmd.Reply:
        """Sends and waits for the reply."""
        with self._lock:
            self._next_id += 1
            cid = self._next_id
            self._waited.add(cid)
        self._commands.put(cmd.Envelope(cid, command, sender))
        return self._wait_reply(cid, timeout)

    def _wait_reply(self, cid: int, timeout: float) -> cmd.Reply:
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                if cid in self._received:
                    self._waited.discard(cid)
                    return self._received.pop(cid)
            self._pump(min(0.05, max(0.0, deadline - time.monotonic())))
            if not self._process.is_alive():
                self._pump(1.0)  # a reply put just before the process exited may still be on its way
                with self._lock:
                    if cid in self._received:
                        continue
                    self._waited.discard(cid)
                raise RuntimeError(f"the loop process exited (code {self._process.exitcode})")
            if time.monotonic() > deadline:
                with self._lock:
                    self._waited.discard(cid)
                raise TimeoutError(f"no reply to command {cid} within {timeout} s")

    def _pump(self, timeout: float) -> None:
        try:
            reply = self._replies.get(timeout=timeout) if timeout > 0 else self._replies.get_nowait()
        except queue.Empty:
            return
        self._file(reply)

    def _file(self, reply: cmd.Reply) -> None:
        """A reply goes to whoever `request`s it, else to `replies()`."""
        with self._lock:
            if reply.id in self._waited:
                self._received[reply.id] = reply
            else:
                self._unclaimed.append(reply)

    def replies(self) -> list[cmd.Reply]:
        """Replies to commands sent with `send` (nobody waits for them), oldest first."""
        while True:
            try:
                self._file(self._replies.get_nowait())
            except queue.Empty:
                break
        with self._lock:
            out = list(self._unclaimed)
            self._unclaimed.clear()
        return out

    def finished_recordings(self) -> list[tuple[str, bool, str]]:
        """Recordings the recorder has closed since the last call: (path, ok, message)."""
        out = []
        if self._recorder is not None:
            while True:
                try:
                    out.append(self._recorder.finished.get_nowait())
                except queue.Empty:
                    break
        return out

    def latest(self) -> Snapshot | None:
        return self._channel.read()

    def sequence(self) -> int:
        return self._channel.sequence()

    def wait_for(self, predicate, timeout: float = 30.0, poll: float = 0.01) -> Snapshot:
        """The first snapshot that satisfies `predicate`; TimeoutError with the last one seen otherwise."""
        deadline = time.monotonic() + timeout
        snap = None
        while time.monotonic() < deadline:
            snap = self.latest()
            if snap is not None and predicate(snap):
                return snap
            if not self._process.is_alive():
                raise RuntimeError(f"the loop process exited (code {self._process.exitcode})")
            time.sleep(poll)
        raise TimeoutError(f"condition not met within {timeout} s; last snapshot: "
                           f"{_describe(snap) if snap is not None else 'none'}")

    def close(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._process.pid is not None:
            self._process.join(timeout)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(1.0)
        for q in (self._commands, self._replies):
            q.close()
            q.cancel_join_thread()
        if self._recorder is not None:
            self._recorder.close()  # after the loop has stopped: everything it queued gets written
            self._recorder = None
        self._channel.close()


def _describe(s: Snapshot) -> str:
    return (f"t={s.t:.2f} state={s.run_state} mode={s.mode} orientation_error={np.degrees(s.orientation_error):.3f}"
            f" deg feature_error={s.feature_error:.4f} status={s.qp_status} {s.message}")
