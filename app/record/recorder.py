"""The recorder process: it drains a lossless queue of step and command records from the loop and writes them
to MCAP, so that writing and compressing never run on the loop's time. It only observes.

Queue items: `("open", path, metadata)` starts a file, then `("steps", pickled [packed steps])` and
`CommandRecord`s, then `("close",)` finishes it; `STOP` ends the process. Every file it finishes or drops (nothing
recorded) is reported on `finished` as `(path, ok, message)`, for whoever shows it; a file it cannot write (a
full disk) goes on `status`, for the loop, which then stops queuing and tells the operator.

It leaves stopping to its owner: Ctrl-C and SIGTERM reach the whole process group, and the owner closes the file
in order. If the owner dies, it closes the file with its index and exits by itself.
"""

from __future__ import annotations

import os
import pickle
import queue
import signal
from pathlib import Path

from app.record.mcap_file import SessionWriter
from app.record.records import CommandRecord, StepRecord

STOP = "stop"
CUT_SHORT = "cut short; `orbit-teleop recover {path}` rewrites it with its index"


def ignore_stop_signals() -> None:
    """A child process of the app: the terminal's Ctrl-C and a group's SIGTERM are for the app to act on, in order
    (closing recordings first); the child stops when told, or when its parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM))


def normal_priority() -> None:
    """A recorder started by the loop inherits its real-time priority: it must never compete with it."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, max(0, os.getpriority(os.PRIO_PROCESS, 0)))
    except OSError:
        pass


def _why(e: OSError) -> str:
    return (e.strerror or str(e)).lower() if e.strerror else str(e)


class _File:
    """The file being written: a write error ends it (reported), never the process."""

    def __init__(self, finished, status):
        self.finished, self.status = finished, status
        self.writer: SessionWriter | None = None
        self.path = ""

    def open(self, path: str, metadata: dict) -> None:
        self.close()
        self.path = path
        try:
            self.writer = SessionWriter(path, metadata)
        except OSError as e:
            self._failed(f"cannot write: {_why(e)}", wrote=False)

    def write(self, method, *args) -> None:
        """`method(writer, *args)` (a SessionWriter method), unless the file has failed."""
        if self.writer is None:
            return
        try:
            method(self.writer, *args)
        except OSError as e:
            self._failed(_why(e))

    def close(self, drop_empty: bool = True) -> None:
        """`drop_empty`: a file without a control step is deleted (and reported), not kept (but when the owner
        died: then whatever reached the file stays)."""
        writer, self.writer = self.writer, None
        if writer is None:
            return
        try:
            writer.close()
        except OSError as e:
            self.writer = writer
            self._failed(_why(e))
            return
        if writer.steps == 0 and drop_empty:
            Path(writer.path).unlink(missing_ok=True)
            self.finished.put((str(writer.path), False, "nothing recorded: no control step ran while recording "
                                                        "(the robot was paused); the empty file was not kept"))
            return
        self.finished.put((str(writer.path), True, f"{writer.steps} steps"))

    def _failed(self, reason: str, wrote: bool = True) -> None:
        writer, self.writer = self.writer, None
        if writer is not None:
            try:
                writer.close()
                kept = "closed with its index up to the failure"
            except OSError:
                kept = CUT_SHORT.format(path=self.path)
            reason = f"{reason}; the file is {kept}"
        self.status.put(("failed", self.path, reason))


def _recorder_main(items, finished, status) -> None:
    ignore_stop_signals()
    normal_priority()
    parent = os.getppid()
    current = _File(finished, status)
    orphaned = False
    try:
        while True:
            try:
                item = items.get(timeout=0.25)
            except queue.Empty:
                current.write(SessionWriter.maybe_flush)
                if os.getppid() != parent:  # the owner is gone: close the file properly and stop
                    orphaned = True
                    break
                continue
            if item == STOP:
                break
            kind = item[0] if isinstance(item, tuple) and item else None
            if kind == "open":
                current.open(item[1], item[2])
            elif kind == "close":
                current.close()
            elif kind == "steps":
                for packed in pickle.loads(item[1]):  # the loop's own bytes, pickled in its flush
                    current.write(SessionWriter.step, StepRecord.unpack(packed))
            elif isinstance(item, CommandRecord):
                current.write(SessionWriter.command, item)
            elif kind == "plan":
                current.write(SessionWriter.plan, item[1])
    finally:
        current.close(drop_empty=not orphaned)


class RecorderProcess:
    """Started by the loop process (so that it can start another when one dies); the loop `put`s into `queue`.
    Nothing is dropped while it lives: the queue is unbounded, and `close` waits until everything queued is on
    disk. `status` carries its failures to the loop; `finished` its files to whoever shows them."""

    def __init__(self, ctx, finished):
        self.queue = ctx.Queue()
        self.status = ctx.Queue()
        self.finished = finished
        self._process = ctx.Process(target=_recorder_main, args=(self.queue, finished, self.status),
                                    name="orbit-teleop-recorder", daemon=True)
        with blocked_stop_signals():
            self._process.start()

    @property
    def pid(self) -> int | None:
        return self._process.pid

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    def death(self) -> str:
        """Why the process is gone (its exit code or signal), for the operator."""
        return describe_exit("the recorder process", self._process.exitcode)

    def failure(self) -> tuple[str, str] | None:
        """A write failure it reported since the last call: (path, reason)."""
        try:
            _, path, reason = self.status.get_nowait()
        except queue.Empty:
            return None
        return path, reason

    def close(self, timeout: float = 8.0) -> None:
        stop_process(self._process, self.queue, timeout, (self.queue, self.status))


def stop_process(process, inbox, timeout: float, queues) -> None:
    """A child process told to stop through `inbox` (STOP), waited for up to `timeout`, killed if it lingers;
    its `queues` closed without waiting on what they still hold."""
    if process.is_alive():
        inbox.put(STOP)
        process.join(timeout)
    if process.is_alive():
        process.kill()
        process.join(1.0)
    for q in queues:
        q.close()
        q.cancel_join_thread()


class blocked_stop_signals:
    """SIGINT and SIGTERM held back while a child process starts: it inherits the mask, so a Ctrl-C that comes
    before it has set its own handlers waits instead of killing it with a traceback (`ignore_stop_signals`)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self):
        self._old = signal.pthread_sigmask(signal.SIG_BLOCK, self.SIGNALS)
        return self

    def __exit__(self, *exc):
        signal.pthread_sigmask(signal.SIG_SETMASK, self._old)


def describe_exit(what: str, code: int | None) -> str:
    if code is None:
        return f"{what} is running"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"{what} was killed by {name}" + (" (out of memory?)" if -code == signal.SIGKILL else "")
    return f"{what} exited with status {code}"


def recording_name(name: str) -> str:
    """A file name for the record directory (no directories, `.mcap` added)."""
    from app.config.errors import Refusal

    name = name.strip()
    if not name:
        import time

        return time.strftime("session-%Y%m%d-%H%M%S.mcap")
    if Path(name).name != name or name.startswith("."):
        raise Refusal("StartRecording", f"{name!r} must be a plain file name")
    return name if name.endswith(".mcap") else name + ".mcap"
