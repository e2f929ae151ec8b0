"""The loop process: build the session, then step it at a fixed rate, apply commands between steps and publish
snapshots, until told to stop. Nothing here imports a UI."""

from __future__ import annotations

import gc
import os
import queue
import time
import traceback
from pathlib import Path

from app.config.errors import InputError, Refusal
from app.ipc.channel import LatestValue
from app.record.feed import RecorderFeed
from app.record.metadata import session_metadata
from app.record.recorder import CUT_SHORT, ignore_stop_signals
from app.record.records import CommandRecord, command_fields
from app.server import commands as cmd
from app.server.pacing import FINE_WAIT_S, Pacer, raise_priority, sleep_until
from app.server.publisher import Publisher
from app.server.spec import STARTUP_ID, LoopSpec, check_speed

HEALTH_CHECK_S = 0.2  # how often the loop looks at the planner process's health (paused too)


def run_loop(spec: LoopSpec, commands, replies, channel_name: str, stop, finished=None) -> None:
    """The child process: build the session, then step, apply commands and publish until told to stop.
    `finished`: where the recorder reports the files it closes (None: recording off)."""
    ignore_stop_signals()
    channel = LatestValue(channel_name, create=False)
    try:
        session = spec.build_session()
    except InputError as e:
        replies.put(cmd.Reply(STARTUP_ID, False, str(e)))
        channel.close()
        return
    except Exception as e:  # a failed start is reported, never silent
        replies.put(cmd.Reply(STARTUP_ID, False, f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
        channel.close()
        return
    recorder = _Recording(finished, spec, session) if finished is not None else None  # at normal priority
    priority = raise_priority() if spec.raise_priority else "normal"
    pacer = Pacer(session.settings.dt, spec.speed, spec.timing_window, spec.max_lag_periods)
    if recorder is not None and spec.record_path:
        session.recording = recorder.start(spec.record_path)
    publisher = Publisher(session, pacer, channel, priority, spec.publish_hz, spec.detail_hz)
    if recorder is not None:
        publisher.annotate = recorder.annotate
    gc.freeze()  # the session's objects leave the collector's generations: no long collection pauses the loop
    publisher.now()
    replies.put(cmd.Reply(STARTUP_ID, True, f"{session.robot.config.name} ready"))
    was_stepping = False
    parent = os.getppid()
    health, next_health = session.planner_health(), 0.0
    try:
        while not stop.is_set():
            if os.getppid() != parent:  # the app died without stopping us (SIGKILL): never run unattended
                break
            now = time.monotonic()
            if recorder is not None and recorder.check(now):
                publisher.now()  # the operator hears of a failed recording at once
            if now >= next_health:
                next_health = now + HEALTH_CHECK_S
                now_health = session.planner_health()
                if now_health != health:  # the planner ready, or gone: said at once
                    health = now_health
                    publisher.now()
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
                    recorder.feed.command(_command_record(session, env, answers[-1], steps_before))
                try:
                    env = commands.get_nowait()
                except queue.Empty:
                    env = None
            if answers:  # published before answering: a reply means the snapshot already shows its effect (while
                publisher.after_commands()  # stepping, the camera image and the capsules come with the next detail)
                for answer in answers:
                    replies.put(answer)
            if not session.wants_step():
                was_stepping = False
                continue
            now = time.perf_counter()
            if now < pacer.due:
                if pacer.due - now > FINE_WAIT_S:
                    continue
                sleep_until(pacer.due)
                now = time.perf_counter()
            if not was_stepping:
                pacer.restart()
                now = pacer.due
            was_stepping = True
            pacer.started_step(now, session.t)
            try:
                if session.advance():
                    pacer.controller.append(session.rig.controller_seconds)
                    event = session.plan_event()  # looked at every step: what changed is what a file keeps
                    if recorder is not None and recorder.path:
                        recorder.feed.step(session.packed_step_record())
                        if event is not None:
                            recorder.feed.plan(event)
            except Exception as e:  # the loop survives a failed step; the robot is stopped
                session.run_state = "paused"
                session.message = f"step failed, paused: {type(e).__name__}: {e}"
                was_stepping = False
            publisher.after_step(time.perf_counter())
            pacer.finished_step(now)
    finally:
        if recorder is not None:
            recorder.close()  # the open file is finished with its index, everything queued written
        session.close()  # the planner's process, a renderer
        channel.close()


class _Recording:
    """The loop's recorder: its process (started here, so that another can start when one dies), the feed, and
    what the loop's recordings carry: the scenario the loop started from, how it was started, and the commands
    since (the feed's log), so that a replay can rebuild the state a file begins in.

    The recorder's health is looked at a few times a second: when it dies or cannot write (a full disk), the loop
    stops queuing for it at once, and says why (`error`, in every snapshot); the next StartRecording starts a new
    recorder if the old one is gone.
    """

    CHECK_S = 0.2

    def __init__(self, finished, spec: LoopSpec, session):
        import multiprocessing as mp

        from app.record.recorder import RecorderProcess

        self._ctx, self._finished, self._make = mp.get_context("spawn"), finished, RecorderProcess
        self.process = RecorderProcess(self._ctx, finished)
        self.feed = RecorderFeed(self.process.queue)
        self.spec, self.session = spec, session
        self.initial_scenario = session.scenario.data
        self.error = ""
        self._next_check = 0.0

    @property
    def path(self) -> str:
        return self.feed.path

    def start(self, path: str) -> str:
        if not self.process.alive:  # a recorder that died: a new one, with a new queue
            self.process.close(timeout=0.0)
            self.process = self._make(self._ctx, self._finished)
            self.feed = RecorderFeed(self.process.queue, log=self.feed.log)
        s = self.session
        meta = session_metadata("session", s.robot.config, self.initial_scenario, s.settings,
                                use_scenario_target=self.spec.scenario is not None, speed=self.spec.speed,
                                prelude=list(self.feed.log), start_step=s.steps,
                                planner_answers_before=s.recording_starts())
        self.error = ""
        return self.feed.start(str(Path(path).resolve()), meta)

    def stop(self) -> str:
        return self.feed.stop()

    def new_path(self, name: str) -> str:
        from app.record.recorder import recording_name

        directory = self.spec.record_dir or Path(self.spec.record_path).parent
        return str(Path(directory) / recording_name(name))

    def check(self, now: float) -> bool:
        """Whether the recorder failed since the last look (then nothing more is queued for it)."""
        if now < self._next_check:
            return False
        self._next_check = now + self.CHECK_S
        failure = self.process.failure()
        if failure is None and self.process.alive:
            return False
        if failure is not None:
            path, reason = failure
        else:
            path, reason = self.feed.path, self.process.death()
            if path:
                reason += "; the file is " + CUT_SHORT.format(path=path)
        self.feed.abandon()
        self.session.recording = ""
        self.error = f"{path}: {reason}" if path else reason
        return True

    def annotate(self, snap) -> None:
        snap.recording_error = self.error
        snap.recording_queued = self.feed.queued

    def close(self) -> None:
        if self.path:
            self.feed.stop()
        self.process.close()


def _command_record(session, env: cmd.Envelope, reply: cmd.Reply, steps_before: int) -> CommandRecord:
    fields = command_fields(env.command)
    if isinstance(env.command, cmd.LoadScenario) and reply.ok:
        fields["scenario_data"] = session.scenario.data  # the file may change: keep what was loaded
    return CommandRecord(step=steps_before, t=session.t, wall_time=time.time(), sender=env.sender,
                         name=type(env.command).__name__, fields=fields, ok=reply.ok, message=reply.message)


def _apply(session, pacer: Pacer, env: cmd.Envelope, recorder: _Recording | None = None) -> cmd.Reply:
    c = env.command
    try:
        if isinstance(c, (cmd.StartRecording, cmd.StopRecording)):
            session.check_sender(env.sender, type(c).__name__)
            if recorder is None:
                raise Refusal(type(c).__name__, "recording is off (start the app with a record directory)")
            if isinstance(c, cmd.StopRecording):
                path = recorder.stop()
                message = f"recording stopped: {path}" if path else "not recording"
            else:
                message = f"recording to {recorder.start(recorder.new_path(c.name))}"
            session.recording = recorder.path
        elif isinstance(c, cmd.SetSpeed):
            session.check_sender(env.sender, "SetSpeed")
            pacer.set_speed(check_speed(c.factor, error=Refusal))
            message = f"speed x{pacer.speed:g}"
        else:
            message = session.apply(c, env.sender)
            if isinstance(c, (cmd.Reset, cmd.LoadScenario)):
                pacer.dt = session.settings.dt  # a scenario may bring its own control period
                pacer.restart()
                pacer.reset_stats()
    except InputError as e:
        return cmd.Reply(env.id, False, str(e), env.sender)
    except Exception as e:  # a command that breaks is refused, the loop goes on
        return cmd.Reply(env.id, False, f"{type(c).__name__} failed: {type(e).__name__}: {e}", env.sender)
    return cmd.Reply(env.id, True, message, env.sender)
